"""``Lorentz``: the hyperboloid model as an ``nn.Module`` that owns ``c`` and calls
``hypergeo.lorentz``."""

from __future__ import annotations

import torch
from torch import Tensor

from . import lorentz as L
from . import poincare as P
from . import validation as V
from .base import HyperbolicManifold, _size
from .precision import float32_math
from .ranking import HyperboloidRanking

__all__ = ["Lorentz"]


class Lorentz(HyperbolicManifold):
    r"""The hyperboloid ``{x in R^{D+1} : -x0^2 + |x_1:|^2 = -1/c, x0 > 0}`` of curvature ``-c``.

    Args:
        c: positive curvature magnitude. Default 1. (geoopt's ``Lorentz(k)`` is ``c = 1/k``.)
        learnable: make ``c`` a trainable parameter (``softplus(raw_c)``, starting at ``c``),
            as :class:`~hypergeo.PoincareBall`.

    Points and tangent vectors are ``(..., D+1)``, **time coordinate first**, the manifold axis
    last. The methods are those of :mod:`hypergeo.lorentz` without ``c`` (the Riemannian core
    of :class:`~hypergeo.Manifold`), plus :meth:`to_ball` / :meth:`from_ball`, the exact
    isometries to and from :class:`~hypergeo.PoincareBall` of the same curvature. The
    hyperboloid has no gyrovector operations (``mobius_add`` & co.): it is not a
    :class:`~hypergeo.manifolds.GyrovectorSpace`. Points are read from their spatial part
    ``x_1:`` (``x0`` is checked, then recomputed); tangent vectors ``u`` at ``x`` must satisfy
    ``<x, u>_L = 0`` to rounding (:meth:`proju` puts any vector there).

    Example:
        >>> import torch, hypergeo
        >>> H = hypergeo.Lorentz(c=1.0)
        >>> x = H.expmap0(torch.tensor([0.0, 3.0, 4.0]))  # (0, v): tangent at the origin
        >>> x.shape, round(float(H.dist0(x)), 6)
        (torch.Size([3]), 5.0)
        >>> p = H.to_ball(x)  # the same point on PoincareBall(c=1), (..., D)
        >>> round(float(hypergeo.PoincareBall(c=1.0).dist0(p)), 5)
        5.0
    """

    _space = "the hyperboloid"

    def _neighbour_ranking(self, like: Tensor) -> HyperboloidRanking:
        """``t = sinh^2(s d / 2)`` (:class:`~hypergeo.manifolds.ranking.HyperboloidRanking`)."""
        return HyperboloidRanking(self._wide_curv(like))

    def check_point(self, x: Tensor, name: str = "x") -> Tensor:
        """Raise ``ValueError`` naming ``name`` unless ``x: (..., D+1)`` is finite, ``x0 > 0``
        and ``x0 = sqrt(1/c + |x_1:|^2)`` up to rounding
        (:func:`hypergeo.manifolds.validation.check_hyperboloid`); return ``x``. Runs even when
        value checks are switched off."""
        L._check_point(x, name)
        V.check_hyperboloid(x, self._sqrt_c(), name, force=True)
        return x

    def check_vector(self, u: Tensor, name: str = "u") -> Tensor:
        """Raise ``ValueError`` unless ``u: (..., D+1)`` is a finite ambient vector."""
        L._check_point(u, name)
        V.check_finite(u, name, "ambient vectors", force=True)
        return u

    def check_tangent(self, x: Tensor, u: Tensor, name: str = "u", at: str = "x") -> Tensor:
        """Raise ``ValueError`` naming ``name`` unless ``u`` is finite and tangent at ``x``
        (``|<x, u>_L| <= tol |x| |u|``, ``tol`` the rounding bound); return ``u``."""
        L._check_pair(x, u, at, name)
        V.check_tangent_lorentz(x, u, self._sqrt_c(), name, at, force=True)
        return u

    def _tangent_checks(self, x: Tensor | None, u: Tensor, name: str, at: str) -> None:
        if V.active():
            if x is None:
                x, at = self.origin(u.shape, dtype=u.dtype, device=u.device), "the origin"
            V.check_tangent_lorentz(x, u, self._sqrt_c(), name, at)

    # --- the Riemannian core -------------------------------------------------------------

    @float32_math
    def minkowski_inner(self, u: Tensor, v: Tensor, keepdim: bool = False) -> Tensor:
        """``-u0 v0 + <u_1:, v_1:>``; see :func:`hypergeo.lorentz.minkowski_inner`."""
        return L.minkowski_inner(u, v, keepdim=keepdim)

    def origin(
        self, *size: int, dtype: torch.dtype | None = None, device: torch.device | None = None
    ) -> Tensor:
        """``(1/sqrt(c), 0, ..., 0)`` of shape ``size = (..., D+1)``."""
        size = _size(size)
        if size[-1] < 2:
            raise ValueError(f"size must end with D+1 >= 2 (the time coordinate first), got {size}")
        zeros = torch.zeros((*size[:-1], size[-1] - 1), dtype=dtype, device=device)
        R = self._curv(zeros).rsqrt().expand(*size[:-1], 1)  # differentiable in a learnable c
        return torch.cat([R, zeros], dim=-1)

    @float32_math
    def project(self, x: Tensor) -> Tensor:
        """Recompute ``x0`` from ``x_1:``; see :func:`hypergeo.lorentz.project`."""
        L._check_point(x, "x")
        self._vectors((x, "x"))  # any finite vector: putting it on the hyperboloid is the job
        return L._project(x, self._curv(x))

    @float32_math
    def proju(self, x: Tensor, v: Tensor) -> Tensor:
        """``v + c <x, v>_L x``; see :func:`hypergeo.lorentz.proju`."""
        L._check_pair(x, v, "x", "v")
        self._points((x, "x"))
        self._vectors((v, "v"))
        return L._proju(x, v, self._curv(x))

    @float32_math
    def egrad2rgrad(self, x: Tensor, g: Tensor) -> Tensor:
        """``proju(x, J g)``; see :func:`hypergeo.lorentz.egrad2rgrad`."""
        L._check_pair(x, g, "x", "g")
        self._points((x, "x"))
        self._vectors((g, "g"))
        return L._egrad2rgrad(x, g, self._curv(x))

    @float32_math
    def inner(self, x: Tensor, u: Tensor, v: Tensor, keepdim: bool = False) -> Tensor:
        """``<u, v>_L`` on ``T_x``; see :func:`hypergeo.lorentz.inner`."""
        L._check_pair(x, u, "x", "u")
        L._check_pair(x, v, "x", "v")
        self._points((x, "x"))
        self._tangent_checks(x, u, "u", "x")
        self._tangent_checks(x, v, "v", "x")
        return L._inner(x, u, v, self._curv(x), keepdim)

    @float32_math
    def norm(self, x: Tensor, u: Tensor, keepdim: bool = False) -> Tensor:
        """``sqrt(<u, u>_L)``; see :func:`hypergeo.lorentz.norm`."""
        L._check_pair(x, u, "x", "u")
        self._points((x, "x"))
        self._tangent_checks(x, u, "u", "x")
        return L._tangent_norm(x, u, self._curv(x), keepdim)

    @float32_math
    def expmap0(self, u: Tensor) -> Tensor:
        """``exp_o(u)``, ``u0 = 0``; see :func:`hypergeo.lorentz.expmap0`."""
        L._check_point(u, "u")
        self._tangent_checks(None, u, "u", "the origin")
        return L._expmap0(u, self._curv(u))

    @float32_math
    def logmap0(self, y: Tensor) -> Tensor:
        """``log_o(y)``; see :func:`hypergeo.lorentz.logmap0`."""
        L._check_point(y, "y")
        self._points((y, "y"))
        return L._logmap0(y, self._curv(y))

    @float32_math
    def expmap(self, x: Tensor, u: Tensor) -> Tensor:
        """``exp_x(u)``; see :func:`hypergeo.lorentz.expmap`."""
        L._check_pair(x, u, "x", "u")
        self._points((x, "x"))
        self._tangent_checks(x, u, "u", "x")
        return L._expmap(x, u, self._curv(x))

    @float32_math
    def logmap(self, x: Tensor, y: Tensor) -> Tensor:
        """``log_x(y)``; see :func:`hypergeo.lorentz.logmap`."""
        L._check_pair(x, y, "x", "y")
        self._points((x, "x"), (y, "y"))
        return L._logmap(x, y, self._curv(x))

    @float32_math
    def dist(self, x: Tensor, y: Tensor, keepdim: bool = False) -> Tensor:
        """Geodesic distance; see :func:`hypergeo.lorentz.dist`."""
        L._check_pair(x, y, "x", "y")
        self._points((x, "x"), (y, "y"))
        return L._dist(x, y, self._curv(x), keepdim)

    @float32_math
    def dist0(self, x: Tensor, keepdim: bool = False) -> Tensor:
        """``asinh(s|x_1:|) / s``; see :func:`hypergeo.lorentz.dist0`."""
        L._check_point(x, "x")
        self._points((x, "x"))
        return L._dist0(x, self._curv(x), keepdim)

    @float32_math
    def cdist(self, x: Tensor, y: Tensor) -> Tensor:
        """Pairwise geodesic distances ``(..., N, M)``; see :func:`hypergeo.lorentz.cdist`."""
        P._check_point_sets(x, y, "x", "y")
        L._check_point(x, "x")
        self._points((x, "x"), (y, "y"))
        return L._cdist(x, y, self._curv(x))

    @float32_math
    def transp(self, x: Tensor, y: Tensor, v: Tensor) -> Tensor:
        """Parallel transport ``x -> y``; see :func:`hypergeo.lorentz.transp`."""
        L._check_pair(x, y, "x", "y")
        L._check_pair(x, v, "x", "v")
        self._points((x, "x"), (y, "y"))
        self._tangent_checks(x, v, "v", "x")
        return L._transp(x, y, v, self._curv(x))

    @float32_math
    def transp0(self, y: Tensor, u: Tensor) -> Tensor:
        """Parallel transport ``o -> y``; see :func:`hypergeo.lorentz.transp0`."""
        L._check_pair(y, u, "y", "u")
        self._points((y, "y"))
        self._tangent_checks(None, u, "u", "the origin")
        return L._transp0(y, u, self._curv(y))

    @float32_math
    def transp0back(self, x: Tensor, u: Tensor) -> Tensor:
        """Parallel transport ``x -> o``; see :func:`hypergeo.lorentz.transp0back`."""
        L._check_pair(x, u, "x", "u")
        self._points((x, "x"))
        self._tangent_checks(x, u, "u", "x")
        return L._transp0back(x, u, self._curv(x))

    @float32_math
    def einstein_midpoint(
        self, x: Tensor, weights: Tensor | None = None, *, dim: int = -2, keepdim: bool = False
    ) -> Tensor:
        """The weighted Lorentzian centroid (the Einstein midpoint of the ball, read on the
        hyperboloid); see :func:`hypergeo.lorentz.centroid`."""
        dim = P._check_midpoint(x, weights, dim)
        L._check_point(x, "x")
        self._points((x, "x"))
        if weights is not None:
            V.check_weights(weights)
        return L._centroid(x, weights, self._curv(x), dim, keepdim)

    centroid = einstein_midpoint

    # --- features ------------------------------------------------------------------------

    def ambient_dim(self, dim: int) -> int:
        """``dim + 1``: points of ``H^dim`` have ``dim + 1`` coordinates, the time one first."""
        return dim + 1

    @float32_math
    def expmap0_features(self, v: Tensor) -> Tensor:
        """``exp_o((0, v))`` of Euclidean features ``v: (..., D) -> (..., D+1)``.

        The tangent space at the origin is ``{(0, v)}`` with the Euclidean metric, so ``v``
        are orthonormal coordinates: the same point as ``PoincareBall.expmap0(v / 2)`` (the
        ball's metric at its origin is ``4 g^E``). Identity Jacobian at ``v = 0``."""
        P._check_point(v, "v")
        if V.active():
            V.check_finite(v, "v", "tangent vectors")
        return L._expmap0(torch.cat([torch.zeros_like(v[..., :1]), v], dim=-1), self._curv(v))

    @float32_math
    def logmap0_features(self, x: Tensor) -> Tensor:
        """The spatial part of ``log_o(x)``: ``x: (..., D+1) -> (..., D)`` Euclidean features,
        ``asinh(s|x_1:|) x_1: / (s|x_1:|)`` (twice ``PoincareBall.logmap0`` of the same
        point)."""
        L._check_point(x, "x")
        self._points((x, "x"))
        xs = x[..., 1:]
        S = self._curv(x).sqrt() * P._norm(xs)
        return (torch.asinh(S) / S) * xs

    def _origin_tangent(self, g: Tensor) -> Tensor:
        return torch.cat([torch.zeros_like(g[..., :1]), g[..., 1:]], dim=-1)

    # --- the ball ------------------------------------------------------------------------

    @float32_math
    def to_ball(self, x: Tensor) -> Tensor:
        """The same points on :class:`~hypergeo.PoincareBall` of this curvature:
        ``x_1: / (1 + s x0)``, ``(..., D+1) -> (..., D)``; see
        :func:`hypergeo.lorentz.lorentz_to_poincare`."""
        L._check_point(x, "x")
        self._points((x, "x"))
        return L._to_ball(x, self._curv(x))

    @float32_math
    def from_ball(self, p: Tensor) -> Tensor:
        """Points of :class:`~hypergeo.PoincareBall` of this curvature on the hyperboloid,
        ``(..., D) -> (..., D+1)``; see :func:`hypergeo.lorentz.poincare_to_lorentz`."""
        P._check_point(p, "p")
        if V.active():
            V.check_ball(p, self._sqrt_c(), "p")
        return L._from_ball(p, self._curv(p))
