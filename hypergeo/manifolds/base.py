"""The manifold interface every hypergeo layer is written against."""

from __future__ import annotations

from abc import ABC, abstractmethod

from torch import Tensor, nn

from . import poincare as P
from . import validation as V


class Manifold(nn.Module, ABC):
    """A model of a constant-curvature space with the Poincaré-ball method names.

    Concrete manifolds: :class:`~hypergeo.PoincareBall` (curvature ``-c``) and
    :class:`~hypergeo.Euclidean` (flat). Layers take ``manifold=`` and call only these
    methods, so swapping the object switches a layer between hyperbolic and Euclidean space.
    Points and tangent vectors are ``(..., D)``, the manifold axis last.
    """

    #: ``True`` for flat space, where the maps are identities and midpoints are means.
    is_flat: bool = False

    @abstractmethod
    def check_point(self, x: Tensor, name: str = "x") -> Tensor:
        """Raise ``ValueError`` naming ``name`` unless ``x: (..., D)`` holds finite points of
        the manifold (up to rounding); return ``x``. Runs even when value checks are off."""

    def check_vector(self, u: Tensor, name: str = "u") -> Tensor:
        """Raise ``ValueError`` naming ``name`` unless ``u: (..., D)`` is a finite floating
        tensor (a tangent vector); return ``u``. Runs even when value checks are off."""
        P._check_point(u, name)
        V.check_finite(u, name, "tangent vectors", force=True)
        return u

    def _points(self, *named: tuple[Tensor, str]) -> None:
        """The value checks of the methods: :meth:`check_point` on each ``(points, name)``,
        when value checks are on (:func:`~hypergeo.set_default_validate_args`)."""
        if V.active():
            for t, name in named:
                self.check_point(t, name)

    def _vectors(self, *named: tuple[Tensor, str]) -> None:
        """The value checks of the methods for tangent vectors, when checks are on."""
        if V.active():
            for t, name in named:
                self.check_vector(t, name)

    @abstractmethod
    def mobius_add(self, x: Tensor, y: Tensor) -> Tensor:
        """Gyro-addition ``x (+) y``; ``x, y: (..., D) -> (..., D)``."""

    @abstractmethod
    def mobius_scalar_mul(self, r: Tensor | float, x: Tensor) -> Tensor:
        """Scalar multiplication ``r (x) x``; ``x: (..., D) -> (..., D)``."""

    @abstractmethod
    def mobius_matvec(self, M: Tensor, x: Tensor) -> Tensor:
        """Matrix-vector product ``M (x) x``; ``M: (out, in)``, ``x: (..., in) -> (..., out)``."""

    @abstractmethod
    def expmap(self, x: Tensor, u: Tensor) -> Tensor:
        """Exponential map ``exp_x(u)``; ``x, u: (..., D) -> (..., D)``."""

    @abstractmethod
    def logmap(self, x: Tensor, y: Tensor) -> Tensor:
        """Logarithmic map ``log_x(y)``; ``x, y: (..., D) -> (..., D)``."""

    @abstractmethod
    def expmap0(self, u: Tensor) -> Tensor:
        """Exponential map at the origin; ``u: (..., D) -> (..., D)``."""

    @abstractmethod
    def logmap0(self, y: Tensor) -> Tensor:
        """Logarithmic map at the origin; ``y: (..., D) -> (..., D)``."""

    @abstractmethod
    def dist(self, x: Tensor, y: Tensor, keepdim: bool = False) -> Tensor:
        """Geodesic distance; ``x, y: (..., D) -> (...)``."""

    @abstractmethod
    def project(self, x: Tensor) -> Tensor:
        """Project onto the manifold; ``x: (..., D) -> (..., D)``."""

    @abstractmethod
    def lambda_x(self, x: Tensor, keepdim: bool = False) -> Tensor:
        """Conformal factor of the metric; ``x: (..., D) -> (...)``."""

    @abstractmethod
    def inner(self, x: Tensor, u: Tensor, v: Tensor, keepdim: bool = False) -> Tensor:
        """Riemannian inner product ``<u, v>_x``; ``(..., D) -> (...)``."""

    @abstractmethod
    def norm(self, x: Tensor, u: Tensor, keepdim: bool = False) -> Tensor:
        """Riemannian norm ``|u|_x``; ``(..., D) -> (...)``."""

    @abstractmethod
    def gyration(self, u: Tensor, v: Tensor, w: Tensor) -> Tensor:
        """Gyration ``gyr[u, v] w``; ``(..., D) -> (..., D)``."""

    @abstractmethod
    def transp(self, x: Tensor, y: Tensor, v: Tensor) -> Tensor:
        """Parallel transport of ``v`` from ``x`` to ``y``; ``(..., D) -> (..., D)``."""

    @abstractmethod
    def transp0(self, y: Tensor, u: Tensor) -> Tensor:
        """Parallel transport of ``u`` from the origin to ``y``; ``(..., D) -> (..., D)``."""

    @abstractmethod
    def egrad2rgrad(self, x: Tensor, g: Tensor) -> Tensor:
        """Riemannian gradient from a Euclidean one; ``(..., D) -> (..., D)``."""

    @abstractmethod
    def einstein_midpoint(
        self, x: Tensor, weights: Tensor | None = None, *, dim: int = -2, keepdim: bool = False
    ) -> Tensor:
        """Weighted midpoint over ``dim``; ``x: (..., N, D) -> (..., D)``."""

    @abstractmethod
    def poincare_to_klein(self, x: Tensor) -> Tensor:
        """To the Klein model; ``(..., D) -> (..., D)``."""

    @abstractmethod
    def klein_to_poincare(self, k: Tensor) -> Tensor:
        """From the Klein model; ``(..., D) -> (..., D)``."""

    @abstractmethod
    def cdist(self, x: Tensor, y: Tensor) -> Tensor:
        """Distances ``D_ij = d(x_i, y_j)``; ``(..., N, D), (..., M, D) -> (..., N, M)``."""
