"""``PoincareBall``: an ``nn.Module`` that owns a curvature and calls ``hypergeo.poincare``."""

from __future__ import annotations

import torch
from torch import Tensor

from . import poincare as P
from . import validation as V
from .base import GyrovectorSpace, HyperbolicManifold, _size, inverse_softplus
from .precision import float32_math
from .ranking import ConformalRanking

__all__ = ["PoincareBall", "inverse_softplus"]


class PoincareBall(HyperbolicManifold, GyrovectorSpace):
    r"""The Poincaré ball ``{x : c|x|^2 < 1}`` of curvature ``-c`` (radius ``1/sqrt(c)``).

    Args:
        c: positive curvature magnitude (the paper's ``c < 0`` is ``-c`` here). Default 1.
        learnable: make ``c`` a trainable parameter, stored as ``softplus(raw)`` with ``raw``
            initialised by the inverse softplus, so ``PoincareBall(0.7, learnable=True).c``
            is 0.7 at start and stays positive under any update.

    All methods are those of :mod:`hypergeo.poincare` without the ``c`` argument; points and
    tangent vectors are ``(..., D)``. A fixed curvature is kept as a Python float and cast to
    each input's dtype, so float64 inputs see ``c`` exactly; a learnable one follows the
    module's dtype and device (``.double()``, ``.to(device)``).

    Example:
        >>> import torch, hypergeo
        >>> ball = hypergeo.PoincareBall(c=1.0)
        >>> x = ball.expmap0(torch.tensor([0.3, 0.4]))
        >>> round(float(ball.dist(x, torch.zeros(2))), 6)
        1.0
    """

    _space = "the ball"

    def _neighbour_ranking(self, like: Tensor) -> ConformalRanking:
        """``t = |x - y|^2 / L_y`` (:class:`~hypergeo.manifolds.ranking.ConformalRanking`)."""
        return ConformalRanking(self._wide_curv(like))

    def check_point(self, x: Tensor, name: str = "x") -> Tensor:
        """Raise ``ValueError`` naming ``name`` unless ``x: (..., D)`` is finite and
        ``sqrt(c)|x| <= 1`` up to rounding (:func:`hypergeo.manifolds.validation.radius_tolerance`);
        return ``x``. Runs even when value checks are switched off."""
        P._check_point(x, name)
        V.check_ball(x, self._sqrt_c(), name, force=True)
        return x

    # ---------------------------------------------------------------------------------------

    @float32_math
    def mobius_add(self, x: Tensor, y: Tensor) -> Tensor:
        """``x (+) y``; see :func:`hypergeo.poincare.mobius_add`."""
        P._check_pair(x, y, "x", "y")
        self._points((x, "x"), (y, "y"))
        return P._mobius_add(x, y, self._curv(x))

    @float32_math
    def mobius_scalar_mul(self, r: Tensor | float, x: Tensor) -> Tensor:
        """``r (x) x``; see :func:`hypergeo.poincare.mobius_scalar_mul`."""
        P._check_point(x, "x")
        self._points((x, "x"))
        return P._mobius_scalar_mul(r, x, self._curv(x))

    @float32_math
    def mobius_matvec(self, M: Tensor, x: Tensor) -> Tensor:
        """``M (x) x``; ``M: (out, in)``; see :func:`hypergeo.poincare.mobius_matvec`."""
        P._check_point(x, "x")
        self._points((x, "x"))
        return P._mobius_matvec(M, x, self._curv(x))

    @float32_math
    def expmap(self, x: Tensor, u: Tensor) -> Tensor:
        """``exp_x(u)``; see :func:`hypergeo.poincare.expmap`."""
        P._check_pair(x, u, "x", "u")
        self._points((x, "x"))
        self._vectors((u, "u"))
        return P._expmap(x, u, self._curv(x))

    @float32_math
    def logmap(self, x: Tensor, y: Tensor) -> Tensor:
        """``log_x(y)``; see :func:`hypergeo.poincare.logmap`."""
        P._check_pair(x, y, "x", "y")
        self._points((x, "x"), (y, "y"))
        return P._logmap(x, y, self._curv(x))

    @float32_math
    def expmap0(self, u: Tensor) -> Tensor:
        """``exp_0(u)``; see :func:`hypergeo.poincare.expmap0`."""
        P._check_point(u, "u")
        self._vectors((u, "u"))
        return P._expmap0(u, self._curv(u))

    @float32_math
    def logmap0(self, y: Tensor) -> Tensor:
        """``log_0(y)``; see :func:`hypergeo.poincare.logmap0`."""
        P._check_point(y, "y")
        self._points((y, "y"))
        return P._logmap0(y, self._curv(y))

    @float32_math
    def dist(self, x: Tensor, y: Tensor, keepdim: bool = False) -> Tensor:
        """Geodesic distance; see :func:`hypergeo.poincare.dist`."""
        P._check_pair(x, y, "x", "y")
        self._points((x, "x"), (y, "y"))
        return P._dist(x, y, self._curv(x), keepdim)

    @float32_math
    def project(self, x: Tensor) -> Tensor:
        """Clamp onto the open ball; see :func:`hypergeo.poincare.project`."""
        P._check_point(x, "x")
        self._vectors((x, "x"))  # any finite vector: pulling it onto the ball is the job
        return P._project(x, self._curv(x))

    @float32_math
    def lambda_x(self, x: Tensor, keepdim: bool = False) -> Tensor:
        """``2 / (1 - c|x|^2)``; see :func:`hypergeo.poincare.lambda_x`."""
        P._check_point(x, "x")
        self._points((x, "x"))
        return P._lambda_x(x, self._curv(x), keepdim)

    @float32_math
    def inner(self, x: Tensor, u: Tensor, v: Tensor, keepdim: bool = False) -> Tensor:
        """``lambda_x^2 <u, v>``; see :func:`hypergeo.poincare.inner`."""
        P._check_pair(x, u, "x", "u")
        P._check_pair(x, v, "x", "v")
        self._points((x, "x"))
        self._vectors((u, "u"), (v, "v"))
        return P._inner(x, u, v, self._curv(x), keepdim)

    @float32_math
    def norm(self, x: Tensor, u: Tensor, keepdim: bool = False) -> Tensor:
        """``lambda_x |u|``; see :func:`hypergeo.poincare.norm`."""
        P._check_pair(x, u, "x", "u")
        self._points((x, "x"))
        self._vectors((u, "u"))
        return P._tangent_norm(x, u, self._curv(x), keepdim)

    @float32_math
    def gyration(self, u: Tensor, v: Tensor, w: Tensor) -> Tensor:
        """``gyr[u, v] w``; see :func:`hypergeo.poincare.gyration`."""
        P._check_pair(u, v, "u", "v")
        P._check_pair(u, w, "u", "w")
        self._points((u, "u"), (v, "v"))
        self._vectors((w, "w"))
        return P._gyration(u, v, w, self._curv(u))

    @float32_math
    def transp(self, x: Tensor, y: Tensor, v: Tensor) -> Tensor:
        """Parallel transport ``x -> y``; see :func:`hypergeo.poincare.transp`."""
        P._check_pair(x, y, "x", "y")
        P._check_pair(x, v, "x", "v")
        self._points((x, "x"), (y, "y"))
        self._vectors((v, "v"))
        return P._transp(x, y, v, self._curv(x))

    @float32_math
    def transp0(self, y: Tensor, u: Tensor) -> Tensor:
        """Parallel transport ``0 -> y``; see :func:`hypergeo.poincare.transp0`."""
        P._check_pair(y, u, "y", "u")
        self._points((y, "y"))
        self._vectors((u, "u"))
        return P._transp0(y, u, self._curv(y))

    @float32_math
    def egrad2rgrad(self, x: Tensor, g: Tensor) -> Tensor:
        """``g / lambda_x^2``; see :func:`hypergeo.poincare.egrad2rgrad`."""
        P._check_pair(x, g, "x", "g")
        self._points((x, "x"))
        self._vectors((g, "g"))
        return P._egrad2rgrad(x, g, self._curv(x))

    @float32_math
    def einstein_midpoint(
        self, x: Tensor, weights: Tensor | None = None, *, dim: int = -2, keepdim: bool = False
    ) -> Tensor:
        """Weighted Einstein midpoint; see :func:`hypergeo.poincare.einstein_midpoint`."""
        dim = P._check_midpoint(x, weights, dim)
        self._points((x, "x"))
        if weights is not None:
            V.check_weights(weights)
        return P._einstein_midpoint(x, weights, self._curv(x), dim, keepdim)

    @float32_math
    def poincare_to_klein(self, x: Tensor) -> Tensor:
        """``2x / (1 + c|x|^2)``; see :func:`hypergeo.poincare.poincare_to_klein`."""
        P._check_point(x, "x")
        self._points((x, "x"))
        return P._poincare_to_klein(x, self._curv(x))

    @float32_math
    def klein_to_poincare(self, k: Tensor) -> Tensor:
        """``k / (1 + sqrt(1 - c|k|^2))``; see :func:`hypergeo.poincare.klein_to_poincare`."""
        P._check_point(k, "k")
        self._points((k, "k"))
        return P._klein_to_poincare(k, self._curv(k))

    @float32_math
    def cdist(self, x: Tensor, y: Tensor) -> Tensor:
        """Pairwise geodesic distances ``(..., N, M)``; see :func:`hypergeo.poincare.cdist`."""
        P._check_point_sets(x, y, "x", "y")
        self._points((x, "x"), (y, "y"))
        return P._cdist(x, y, self._curv(x))

    # --- the rest of the Riemannian core ---------------------------------------------------

    @float32_math
    def proju(self, x: Tensor, v: Tensor) -> Tensor:
        """The identity: every vector of ``R^D`` is tangent to the ball (``(..., D)``)."""
        P._check_pair(x, v, "x", "v")
        self._points((x, "x"))
        self._vectors((v, "v"))
        return v.expand(torch.broadcast_shapes(x.shape, v.shape))

    def origin(
        self, *size: int, dtype: torch.dtype | None = None, device: torch.device | None = None
    ) -> Tensor:
        """The centre of the ball, zeros of shape ``size = (..., D)``."""
        return torch.zeros(_size(size), dtype=dtype, device=device)

    @float32_math
    def dist0(self, x: Tensor, keepdim: bool = False) -> Tensor:
        """``2/s artanh(s|x|)``; see :func:`hypergeo.poincare.dist0`."""
        P._check_point(x, "x")
        self._points((x, "x"))
        return P._dist0(x, self._curv(x), keepdim)

    @float32_math
    def transp0back(self, x: Tensor, u: Tensor) -> Tensor:
        """Parallel transport ``x -> 0``; see :func:`hypergeo.poincare.transp0back`."""
        P._check_pair(x, u, "x", "u")
        self._points((x, "x"))
        self._vectors((u, "u"))
        return P._transp0back(x, u, self._curv(x))

    def _origin_tangent(self, g: Tensor) -> Tensor:
        return g / 2  # the metric at the origin is lambda_0^2 = 4 times the Euclidean one
