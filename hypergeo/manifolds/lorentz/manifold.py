"""``Lorentz``: the hyperboloid model as an ``nn.Module`` that owns ``c`` and forwards to
:mod:`hypergeo.lorentz`."""

from __future__ import annotations

import torch
from torch import Tensor

from .. import validation as V
from ..ball.math import BALL
from ..base import HyperbolicManifold, RowStep, _size
from ..neighbourhoods import Neighbourhoods
from ..numerics import norm as _norm
from ..numerics import wide_dtype
from ..precision import float32_math
from ..signature import POINT, VECTOR, check_shape, forward, method
from . import fused, kernels, rows
from . import math as L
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

    model = L.HYPERBOLOID

    # --- the functional core, one line each --------------------------------------------------

    project = forward(L.project)
    proju = forward(L.proju)
    egrad2rgrad = forward(L.egrad2rgrad)
    inner = forward(L.inner)
    norm = forward(L.norm)
    expmap0 = forward(L.expmap0)
    logmap0 = forward(L.logmap0)
    expmap = forward(L.expmap)
    logmap = forward(L.logmap)
    dist = forward(L.dist)
    dist0 = forward(L.dist0)
    cdist = forward(L.cdist)
    transp = forward(L.transp)
    transp0 = forward(L.transp0)
    transp0back = forward(L.transp0back)
    einstein_midpoint = forward(L.centroid)
    centroid = einstein_midpoint
    to_ball = forward(L.lorentz_to_poincare)

    @method(u=VECTOR, v=VECTOR)
    def minkowski_inner(self, u: Tensor, v: Tensor, keepdim: bool = False) -> Tensor:
        """``-u0 v0 + <u_1:, v_1:>``; see :func:`hypergeo.lorentz.minkowski_inner`."""
        return L._minkowski_inner(u, v, keepdim)

    def origin(
        self, *size: int, dtype: torch.dtype | None = None, device: torch.device | None = None
    ) -> Tensor:
        """``(1/sqrt(c), 0, ..., 0)`` of shape ``size = (..., D+1)``."""
        size = _size(size)
        if size[-1] < 2:
            raise ValueError(f"size must end with D+1 >= 2 (the time coordinate first), got {size}")
        zeros = torch.zeros((*size[:-1], size[-1] - 1), dtype=dtype, device=device)
        R = self.curvature(zeros).rsqrt().expand(*size[:-1], 1)  # differentiable in a learnable c
        return torch.cat([R, zeros], dim=-1)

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
        check_shape(v, "v")
        if V.active():
            V.check_finite(v, "v", "tangent vectors")
        return fused.exp0_features(v, self.curvature(v))  # a closed-form backward

    @method(x=POINT)
    def logmap0_features(self, x: Tensor) -> Tensor:
        """The spatial part of ``log_o(x)``: ``x: (..., D+1) -> (..., D)`` Euclidean features,
        ``asinh(s|x_1:|) x_1: / (s|x_1:|)`` (twice ``PoincareBall.logmap0`` of the same
        point)."""
        return fused.log0_features(x, self.curvature(x))  # a closed-form backward

    def orthonormal_at_origin(self, g: Tensor) -> Tensor:
        """``(0, g_1:)``: the tangent space at the origin is ``{(0, v)}``, Euclidean there."""
        return torch.cat([torch.zeros_like(g[..., :1]), g[..., 1:]], dim=-1)

    # --- the optimisers' hook ------------------------------------------------------------

    def step_bound(self, y: Tensor) -> Tensor:
        """Where an optimiser step may land (:mod:`hypergeo.optim` asks every manifold):
        points beyond the optimisers' largest radius, ``sinh(s r) = 1 / (4 eps)`` (``s r =
        15.25`` in float32, ``35.35`` in float64, as the ball's ``1 - 4 eps``), are brought
        back to it along their direction. Beyond it tangent vectors are dominated by rounding
        (``docs/optim.md``)."""
        return L._step_bound(y, self.curvature(y).detach())

    def row_step(self) -> RowStep:
        """The fused per-row kernels of :mod:`hypergeo.manifolds.lorentz.rows` (closed forms on
        per-row scalars, the generic path's vector formulas for far rows and long steps);
        ``c`` a float when fixed, else the detached parameter (as the ball's)."""
        return self._fused_row_step(rows.adam_rows, rows.sgd_rows)

    # --- the ball ------------------------------------------------------------------------

    @float32_math
    def from_ball(self, p: Tensor) -> Tensor:
        """Points of :class:`~hypergeo.PoincareBall` of this curvature on the hyperboloid,
        ``(..., D) -> (..., D+1)``; see :func:`hypergeo.lorentz.poincare_to_lorentz`."""
        check_shape(p, "p")
        c = self.curvature(p)
        if V.active():
            BALL.point(p, "p", c)
        return L._from_ball(p, c)

    # --- hooks ---------------------------------------------------------------------------

    @float32_math
    def point_from_spatial(self, xs: Tensor) -> Tensor:
        """``(sqrt(1/c + |xs|^2), xs)``, ``(..., D) -> (..., D+1)``: the point with this spatial
        part (clamped to the representable range, as every op's output)."""
        check_shape(xs, "xs")
        if V.active():
            V.check_finite(xs, "xs", "spatial coordinates")
        return L._with_time(xs, self.curvature(xs).rsqrt())

    def neighbour_ranking(self, like: Tensor) -> HyperboloidRanking:
        """``t = sinh^2(s d / 2)`` (:class:`~hypergeo.manifolds.lorentz.ranking.
        HyperboloidRanking`)."""
        c = self.curvature(torch.empty((), dtype=wide_dtype(like), device=like.device))
        return HyperboloidRanking(c)

    @float32_math
    def bias_step(self, u: Tensor, bias: Tensor | None, log: bool = False) -> Tensor:
        """The closed form on per-row scalars (:func:`~hypergeo.manifolds.lorentz.kernels.
        exp0_transport`: accurate far from the origin, where the ambient chain ``expmap0``,
        ``transp0``, ``expmap`` loses a tangent's perpendicular part next to its
        ``cosh``-stretched radial one); see :meth:`hypergeo.Manifold.bias_step`."""
        if bias is None:
            return u if log else self.expmap0_features(u)
        c = self.curvature(u)
        if not log:  # the projection of the bias inside the fused Function
            return fused.exp0_transport(u, bias.to(u.dtype), c)
        return kernels.exp0_transport_log0(u, L._project(bias.to(u.dtype), c), c)

    @float32_math
    def from_curvature(self, x: Tensor, c: Tensor | float) -> Tensor:
        """``exp_o(log_o^{(c)} x)``: the point at the same distance from the origin on this
        hyperboloid as ``x`` on the hyperboloid of curvature ``-c``; see
        :meth:`hypergeo.Manifold.from_curvature`."""
        old = torch.as_tensor(c, dtype=x.dtype, device=x.device)
        return L._expmap0(L._logmap0(x, old), self.curvature(x))

    @float32_math
    def transp_from_curvature(self, x: Tensor, y: Tensor, v: Tensor, c: Tensor | float) -> Tensor:
        """Through the origin on spatial parts: with ``u = x_1: / |x_1:|`` (also ``y``'s
        direction) and ``a = <u, v_1:>``, the radial part's Riemannian length is ``a / cosh(sqrt(c)
        r)``, the perpendicular part ``w = v_1: - a u`` (orthogonalised twice) is its own; so
        ``v'_1: = f a u + w`` with ``f = sqrt(c') y0 / (sqrt(c) x0)`` and ``v'_0 = <y_1:, v'_1:> /
        y0`` (tangent at ``y`` by construction; no ambient cancellation at any
        radius); see :meth:`hypergeo.Manifold.transp_from_curvature`."""
        old = torch.as_tensor(c, dtype=x.dtype, device=x.device)
        new = self.curvature(y)
        xs, ys, vs = x[..., 1:], y[..., 1:], v[..., 1:]
        u = xs / _norm(xs).clamp_min(torch.finfo(x.dtype).tiny)
        a = (u * vs).sum(-1, keepdim=True)
        perp = vs - a * u
        perp = perp - (u * perp).sum(-1, keepdim=True) * u  # twice: no radial leak from |u| != 1
        f = (new.sqrt() * y[..., :1]) / (old.sqrt() * x[..., :1])
        ws = (f * a) * u + perp
        w0 = (ys * ws).sum(-1, keepdim=True) / y[..., :1]
        return torch.cat([w0, ws], -1)

    def neighbourhood_midpoint(self, x: Tensor, nb: Neighbourhoods) -> Tensor:
        """The Lorentzian centroid of every neighbourhood from per-point sums
        (:func:`~hypergeo.manifolds.lorentz.kernels.centroid_lorentz`)."""
        return kernels.centroid_lorentz(x, nb, self.curvature(x))

    @float32_math
    def mlr_logits(self, x: Tensor, p: Tensor, a: Tensor) -> Tensor:
        """Ganea's gyroplanes evaluated natively (:func:`~hypergeo.manifolds.lorentz.math.
        mlr_logits`'s kernel): the logits equal the ball's for converted points."""
        return L._mlr_logits(x, p, a, self.curvature(x).reshape(()))
