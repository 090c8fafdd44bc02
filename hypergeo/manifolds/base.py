r"""The manifold interface: a Riemannian core every model implements, plus per-model mixins.

- :class:`Manifold` is the **Riemannian core** (geoopt's ``manifolds/base.py`` list): the point
  and tangent checks, ``expmap`` / ``logmap`` (general and at the origin), ``dist`` / ``cdist`` /
  ``dist0``, the metric (``inner``, ``norm``), parallel transport (``transp``, ``transp0``,
  ``transp0back``), the projections onto the manifold (``project``) and onto a tangent space
  (``proju``), ``egrad2rgrad``, the weighted midpoint, ``origin``, random points and tangent
  vectors, and the derived moves ``retr``, ``retr_transp``, ``expmap_transp``. Every model
  (:class:`~hypergeo.PoincareBall`, :class:`~hypergeo.Lorentz`, :class:`~hypergeo.Euclidean`)
  implements it, so code written against it runs on any of them.
- :class:`GyrovectorSpace` is the **mixin of the conformal ball's gyrovector operations**
  (Möbius addition, scalar and matrix multiplication, gyration, the conformal factor and the
  Klein maps). :class:`~hypergeo.PoincareBall` and :class:`~hypergeo.Euclidean` (flat meaning)
  have it; the hyperboloid does not, and ``isinstance(manifold, GyrovectorSpace)`` says which.
- :class:`HyperbolicManifold` owns a curvature ``-c`` (fixed, or learnable through softplus):
  the shared machinery of the ball and the hyperboloid.

A new model is one functional file (keyword-only ``c``) and one class deriving from
:class:`HyperbolicManifold` (and any mixin it supports).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from . import poincare as P
from . import validation as V

if TYPE_CHECKING:
    from .ranking import NeighbourRanking

__all__ = ["GyrovectorSpace", "HyperbolicManifold", "Manifold", "inverse_softplus"]


def inverse_softplus(c: float) -> float:
    """``softplus^{-1}(c) = c + log(-expm1(-c))``, exact for small and large ``c``."""
    return c + math.log(-math.expm1(-c))


def _size(size: tuple) -> tuple[int, ...]:
    """``origin(2, 3)`` and ``origin((2, 3))`` alike (torch's ``zeros`` convention)."""
    if len(size) == 1 and isinstance(size[0], tuple | list | torch.Size):
        size = tuple(size[0])
    if not size or not all(isinstance(n, int) and n >= 0 for n in size):
        raise ValueError(f"size must be non-negative integers (..., D), got {size!r}")
    return tuple(size)


class Manifold(nn.Module, ABC):
    """The Riemannian core of a model of a constant-curvature space.

    Concrete manifolds: :class:`~hypergeo.PoincareBall` (curvature ``-c``, points ``(..., D)``),
    :class:`~hypergeo.Lorentz` (curvature ``-c``, points ``(..., D+1)``, time coordinate first)
    and :class:`~hypergeo.Euclidean` (flat). Layers take ``manifold=`` and call these methods,
    so swapping the object switches a layer between geometries. Points and tangent vectors are
    ``(..., n)`` (``n`` the model's ambient size), the manifold axis last.

    Abstract: the checks, ``expmap``, ``logmap``, ``expmap0``, ``logmap0``, ``dist``,
    ``cdist``, ``inner``, ``norm``, ``transp``, ``transp0``, ``egrad2rgrad``, ``project``,
    ``proju``, ``origin``, ``einstein_midpoint``. Derived (overridable): ``dist0``,
    ``transp0back``, ``retr``, ``retr_transp``, ``expmap_transp``, ``random_normal``,
    ``random_tangent``.
    """

    #: ``True`` for flat space, where the maps are identities and midpoints are means.
    is_flat: bool = False

    # --- checks --------------------------------------------------------------------------

    @abstractmethod
    def check_point(self, x: Tensor, name: str = "x") -> Tensor:
        """Raise ``ValueError`` naming ``name`` unless ``x: (..., n)`` holds finite points of
        the manifold (up to rounding); return ``x``. Runs even when value checks are off."""

    def check_vector(self, u: Tensor, name: str = "u") -> Tensor:
        """Raise ``ValueError`` naming ``name`` unless ``u: (..., n)`` is a finite floating
        tensor (an ambient vector); return ``u``. Runs even when value checks are off."""
        P._check_point(u, name)
        V.check_finite(u, name, "tangent vectors", force=True)
        return u

    def check_tangent(self, x: Tensor, u: Tensor, name: str = "u") -> Tensor:
        """Raise ``ValueError`` naming ``name`` unless ``u`` is a finite tangent vector at the
        points ``x`` (``(..., n)`` each, broadcast); return ``u``. On the ball and in flat space
        every finite vector is tangent; the hyperboloid checks ``<x, u>_L = 0`` to rounding."""
        return self.check_vector(u, name)

    def _points(self, *named: tuple[Tensor, str]) -> None:
        """The value checks of the methods: :meth:`check_point` on each ``(points, name)``,
        when value checks are on (:func:`~hypergeo.set_default_validate_args`)."""
        if V.active():
            for t, name in named:
                self.check_point(t, name)

    def _vectors(self, *named: tuple[Tensor, str]) -> None:
        """The value checks of the methods for ambient vectors, when checks are on."""
        if V.active():
            for t, name in named:
                self.check_vector(t, name)

    def _tangents(self, *named: tuple[Tensor, Tensor, str]) -> None:
        """The value checks of the methods for tangent vectors ``(x, u, name)``."""
        if V.active():
            for x, u, name in named:
                self.check_tangent(x, u, name)

    # --- the Riemannian core -------------------------------------------------------------

    @abstractmethod
    def expmap(self, x: Tensor, u: Tensor) -> Tensor:
        """Exponential map ``exp_x(u)``; ``x, u: (..., n) -> (..., n)``."""

    @abstractmethod
    def logmap(self, x: Tensor, y: Tensor) -> Tensor:
        """Logarithmic map ``log_x(y)``; ``x, y: (..., n) -> (..., n)``."""

    @abstractmethod
    def expmap0(self, u: Tensor) -> Tensor:
        """Exponential map at the origin; ``u: (..., n) -> (..., n)``."""

    @abstractmethod
    def logmap0(self, y: Tensor) -> Tensor:
        """Logarithmic map at the origin; ``y: (..., n) -> (..., n)``."""

    @abstractmethod
    def dist(self, x: Tensor, y: Tensor, keepdim: bool = False) -> Tensor:
        """Geodesic distance; ``x, y: (..., n) -> (...)``."""

    @abstractmethod
    def cdist(self, x: Tensor, y: Tensor) -> Tensor:
        """Distances ``D_ij = d(x_i, y_j)``; ``(..., N, n), (..., M, n) -> (..., N, M)``."""

    @abstractmethod
    def inner(self, x: Tensor, u: Tensor, v: Tensor, keepdim: bool = False) -> Tensor:
        """Riemannian inner product ``<u, v>_x``; ``(..., n) -> (...)``."""

    @abstractmethod
    def norm(self, x: Tensor, u: Tensor, keepdim: bool = False) -> Tensor:
        """Riemannian norm ``|u|_x``; ``(..., n) -> (...)``."""

    @abstractmethod
    def transp(self, x: Tensor, y: Tensor, v: Tensor) -> Tensor:
        """Parallel transport of ``v`` from ``x`` to ``y``; ``(..., n) -> (..., n)``."""

    @abstractmethod
    def transp0(self, y: Tensor, u: Tensor) -> Tensor:
        """Parallel transport of ``u`` from the origin to ``y``; ``(..., n) -> (..., n)``."""

    @abstractmethod
    def egrad2rgrad(self, x: Tensor, g: Tensor) -> Tensor:
        """Riemannian gradient from a Euclidean one; ``(..., n) -> (..., n)``."""

    @abstractmethod
    def project(self, x: Tensor) -> Tensor:
        """Project onto the manifold (geoopt's ``projx``); ``x: (..., n) -> (..., n)``."""

    @abstractmethod
    def proju(self, x: Tensor, v: Tensor) -> Tensor:
        """Project an ambient vector onto the tangent space at ``x``; ``(..., n) -> (..., n)``."""

    @abstractmethod
    def origin(
        self, *size: int, dtype: torch.dtype | None = None, device: torch.device | None = None
    ) -> Tensor:
        """The origin (base point of ``expmap0``) broadcast to ``size = (..., n)``."""

    @abstractmethod
    def einstein_midpoint(
        self, x: Tensor, weights: Tensor | None = None, *, dim: int = -2, keepdim: bool = False
    ) -> Tensor:
        """Weighted midpoint over ``dim``; ``x: (..., N, n) -> (..., n)``. The same point in
        every model (the Einstein midpoint of the ball is the Lorentzian centroid)."""

    # --- derived, with generic defaults --------------------------------------------------

    def dist0(self, x: Tensor, keepdim: bool = False) -> Tensor:
        """Distance to the origin; ``x: (..., n) -> (...)``."""
        self._points((x, "x"))
        with V.trusted():
            return self.dist(self.origin(x.shape, dtype=x.dtype, device=x.device), x, keepdim)

    def transp0back(self, x: Tensor, u: Tensor) -> Tensor:
        """Parallel transport of ``u`` from ``x`` to the origin; ``(..., n) -> (..., n)``."""
        self._points((x, "x"))
        self._tangents((x, u, "u"))
        with V.trusted():
            return self.transp(x, self.origin(x.shape, dtype=x.dtype, device=x.device), u)

    def retr(self, x: Tensor, u: Tensor) -> Tensor:
        """First-order retraction ``project(x + u)`` (geoopt's ``retr`` on the ball; on the
        hyperboloid: keep ``x_1: + u_1:``, recompute the time coordinate)."""
        self._points((x, "x"))
        self._tangents((x, u, "u"))
        with V.trusted():
            return self.project(x + u)

    def retr_transp(self, x: Tensor, u: Tensor, v: Tensor) -> tuple[Tensor, Tensor]:
        """``y = retr(x, u)`` and ``v`` transported ``x -> y`` (the optimisers' move)."""
        self._points((x, "x"))
        self._tangents((x, u, "u"), (x, v, "v"))
        with V.trusted():
            y = self.retr(x, u)
            return y, self.transp(x, y, v)

    def expmap_transp(self, x: Tensor, u: Tensor, v: Tensor) -> tuple[Tensor, Tensor]:
        """``y = expmap(x, u)`` and ``v`` transported ``x -> y``."""
        self._points((x, "x"))
        self._tangents((x, u, "u"), (x, v, "v"))
        with V.trusted():
            y = self.expmap(x, u)
            return y, self.transp(x, y, v)

    # --- features: Euclidean coordinates of tangent vectors at the origin ------------------

    def ambient_dim(self, dim: int) -> int:
        """The size ``n`` of the points of a ``dim``-dimensional space in this model: ``dim``
        on the ball and in flat space, ``dim + 1`` on the hyperboloid. Layers are sized by
        ``dim`` and take points ``(..., ambient_dim(dim))``."""
        return dim

    def expmap0_features(self, v: Tensor) -> Tensor:
        """Points from Euclidean features: ``exp_0`` of the tangent vector at the origin with
        coordinates ``v: (..., D)`` ``-> (..., ambient_dim(D))`` (``expmap0`` itself on the
        ball and in flat space; the hyperboloid pads the zero time coordinate)."""
        return self.expmap0(v)

    def logmap0_features(self, x: Tensor) -> Tensor:
        """Euclidean features of points, the inverse of :meth:`expmap0_features`:
        ``x: (..., ambient_dim(D)) -> (..., D)``."""
        return self.logmap0(x)

    # --- hooks of the graph and layer code (private: a new model implements them) ----------

    def _neighbour_ranking(self, like: Tensor) -> NeighbourRanking | None:
        """The model's kNN ranking (:mod:`hypergeo.manifolds.ranking`) for points like
        ``like``, which :func:`hypergeo.knn`, ``knn_indices``, ``knn_graph`` and every dynamic
        graph search through; ``None`` (the default): the model has no geodesic kNN."""
        return None

    def _origin_tangent(self, g: Tensor) -> Tensor:
        """Gaussian ``g: (..., n)`` as a tangent vector at the origin with i.i.d. unit
        coordinates in an orthonormal basis of the metric (flat at the origin by default)."""
        return g

    def random_normal(
        self,
        *size: int,
        std: float = 1.0,
        dtype: torch.dtype | None = None,
        device: torch.device | None = None,
        generator: torch.Generator | None = None,
    ) -> Tensor:
        """Random points ``exp_0(v)``, ``v ~ N(0, std^2 I)`` in an orthonormal basis of the
        tangent space at the origin (the wrapped normal); ``-> size = (..., n)``. The geodesic
        distance of a point to the origin is ``std |N(0, I_D)|`` in every model."""
        size = _size(size)
        g = torch.randn(size, generator=generator, dtype=dtype, device=device)
        return self.expmap0(std * self._origin_tangent(g))

    def random_tangent(
        self, x: Tensor, std: float = 1.0, generator: torch.Generator | None = None
    ) -> Tensor:
        """Random tangent vectors at ``x: (..., n)``, i.i.d. ``N(0, std^2)`` coordinates in an
        orthonormal basis of the metric at ``x`` (a Gaussian at the origin, transported)."""
        self._points((x, "x"))
        g = torch.randn(x.shape, generator=generator, dtype=x.dtype, device=x.device)
        with V.trusted():
            return self.transp0(x, std * self._origin_tangent(g))


class GyrovectorSpace(ABC):
    """Mixin: the gyrovector operations of the conformal ball (Ungar 2008).

    :class:`~hypergeo.PoincareBall` implements them with curvature ``-c``;
    :class:`~hypergeo.Euclidean` with flat meaning (``mobius_add = +``, ...). The hyperboloid
    (:class:`~hypergeo.Lorentz`) has no gyrovector structure in its coordinates: layers that
    need these operations check ``isinstance(manifold, GyrovectorSpace)``.
    """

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
    def lambda_x(self, x: Tensor, keepdim: bool = False) -> Tensor:
        """Conformal factor of the metric; ``x: (..., D) -> (...)``."""

    @abstractmethod
    def gyration(self, u: Tensor, v: Tensor, w: Tensor) -> Tensor:
        """Gyration ``gyr[u, v] w``; ``(..., D) -> (..., D)``."""

    @abstractmethod
    def poincare_to_klein(self, x: Tensor) -> Tensor:
        """To the Klein model; ``(..., D) -> (..., D)``."""

    @abstractmethod
    def klein_to_poincare(self, k: Tensor) -> Tensor:
        """From the Klein model; ``(..., D) -> (..., D)``."""


class HyperbolicManifold(Manifold):
    """A model of hyperbolic space of curvature ``-c`` that owns ``c`` (fixed or learnable).

    Args:
        c: positive curvature magnitude (the paper's ``c < 0`` is ``-c`` here). Default 1.
        learnable: make ``c`` a trainable parameter, stored as ``softplus(raw_c)`` with ``raw_c``
            initialised by the inverse softplus, so ``.c`` equals ``c`` at start and stays
            positive under any update.

    A fixed curvature is kept as a Python float and cast to each input's dtype, so float64
    inputs see ``c`` exactly; a learnable one follows the module's dtype and device.
    """

    #: How the model is named in curvature errors ("c must be finite and > 0 (the ball ...").
    _space: str = "hyperbolic space"

    def __init__(self, c: float | Tensor = 1.0, learnable: bool = False) -> None:
        super().__init__()
        P.check_curvature(c, space=self._space)
        value = float(c)
        self.learnable = bool(learnable)
        if self.learnable:
            self.raw_c = nn.Parameter(torch.tensor(inverse_softplus(value)))
            self._c_value: float | None = None
        else:
            self.register_parameter("raw_c", None)
            self._c_value = value

    @property
    def c(self) -> Tensor:
        """The curvature magnitude ``c > 0`` as a tensor (differentiable if learnable)."""
        if self.raw_c is not None:
            return F.softplus(self.raw_c)
        return torch.tensor(self._c_value, dtype=torch.get_default_dtype())

    def _curv(self, like: Tensor) -> Tensor:
        if self.raw_c is not None:
            return F.softplus(self.raw_c).to(dtype=like.dtype, device=like.device)
        return torch.tensor(self._c_value, dtype=like.dtype, device=like.device)

    def _wide_curv(self, like: Tensor) -> Tensor:
        """``c`` as a 0-d tensor on ``like``'s device, in float64 where the device has it (a
        0-d tensor does not promote the float32 tensors it multiplies)."""
        from .ranking import wide_dtype

        return self._curv(torch.empty((), dtype=wide_dtype(like), device=like.device))

    def extra_repr(self) -> str:
        value = float(self.c.detach()) if self.learnable else self._c_value
        return f"c={value:.4g}, learnable={self.learnable}"

    def _sqrt_c(self) -> Tensor | float:
        if self.raw_c is not None:
            return F.softplus(self.raw_c.detach()).sqrt()
        return math.sqrt(self._c_value)
