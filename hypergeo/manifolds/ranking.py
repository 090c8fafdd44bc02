r"""The per-model half of the certified kNN search: ranking scores, their bounds, exact scores.

:func:`hypergeo.knn` (:mod:`hypergeo.graph.search`) is one engine for every model; what it
asks of a model is a :class:`NeighbourRanking`, returned by the manifold's
``_neighbour_ranking(like)`` hook:

- a *ranking score* ``t(x, y)`` that increases with the geodesic distance for a fixed query;
- per search, :class:`Operands`: augmented coordinates ``xa: (B, N, W)``, ``yaT: (B, W, M)``
  whose batched matrix product is a rigorous lower bound ``lb <= t`` (the rounding of the
  product folded in), the exact score of gathered candidates, the exact scores of a few rows
  against all points (the fallback), and the certificate;
- the exact, differentiable distances of the neighbours found.

Models:

- :class:`ConformalRanking` (the Poincaré ball, curvature ``-c``, and flat space): ``t = w_y
  |x - y|^2`` with ``w_y = 1 / L_y`` (``1`` flat), since ``d = 2/s asinh(s sqrt(delta))``
  increases with ``delta = |x - y|^2 / (L_x L_y)``;
- :class:`HyperboloidRanking` (the hyperboloid, curvature ``-c``): ``t = m^2 = sinh^2(s d / 2)
  = T_1 + T_2`` with ``T_1 = sinh^2(s (r_x - r_y) / 2) = (E_x/E_y + E_y/E_x)/4 - 1/2``
  (``E = e^{s r} = S + C``, ``S = s|x_1:|``, ``C = sqrt(1 + S^2)``) and ``T_2 = S_x S_y
  sin^2(theta/2) = (S_x S_y / 4) |x_hat - y_hat|^2`` (unit spatial directions, centred at the
  mean direction of ``y`` as the ball centres its coordinates).

A new model plugs into the search (and so into ``knn``, ``knn_indices``, ``knn_graph`` and
the dynamic graph of every layer) by returning its own :class:`NeighbourRanking`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import torch
from torch import Tensor

from . import lorentz as L
from . import poincare as P

__all__ = [
    "ConformalRanking",
    "HyperboloidRanking",
    "NeighbourRanking",
    "Operands",
    "conformal",
    "direct_norm",
    "gather_rows",
]

#: Coordinates per sub-block of the exact re-rank (4 MiB of float32: within a CPU's last-level
#: cache; 1 MiB blocks measured 10-20% slower at DHANet sizes, from the Python loop).
RERANK_ELEMS = 2**20


def gather_rows(x: Tensor, idx: Tensor) -> Tensor:
    """``out[b, n, j] = x[b, idx[b, n, j]]`` for ``x: (B, M, F)``, ``idx: (B, N, k)``.

    One ``index_select`` on the flattened points (offset by ``b * M``); no ``(B, N, M, F)``
    broadcast is built. Differentiable in ``x`` (the backward is an ``index_add``).
    """
    B, M, F = x.shape
    offset = torch.arange(B, device=idx.device, dtype=idx.dtype).mul_(M).view(B, 1, 1)
    flat = (idx + offset).reshape(-1)
    out = x.reshape(B * M, F).index_select(0, flat)
    return out.view(*idx.shape, F)


def conformal(x: Tensor, sqrt_c: Tensor) -> Tensor:
    """``L_x = (1 - s|x|)(1 + s|x|)`` (``poincare._conformal``), evaluated in float64 when
    ``x`` is in a lower precision (and the device has float64), returned in ``x``'s dtype.

    ``x: (..., D) -> (..., 1)``. Removes the ``1 / (1 - |x|)`` amplification of the rounding
    of ``|x|`` near the boundary. Floored at ``finfo(x.dtype).eps`` like the kernel, so a
    point on the boundary counts as one rounding step inside. Differentiable in ``x`` and
    ``sqrt_c``.
    """
    if x.dtype == torch.float64 or x.device.type == "mps":
        return P._conformal(x, sqrt_c.to(x.dtype))
    n = torch.linalg.vector_norm(x, dim=-1, keepdim=True, dtype=torch.float64)  # no f64 copy
    L_ = P._conformal_of_norm(n, sqrt_c.double()).to(x.dtype)
    return L_.clamp_min(torch.finfo(x.dtype).eps)


def direct_norm(x: Tensor, y: Tensor) -> Tensor:
    """``|x_i - y_j|`` from direct differences, fused (no ``(..., N, M, D)`` temporary).

    ``x: (B, N, D)``, ``y: (B, M, D) -> (B, N, M)``; not differentiable at ``x_i = y_j``, so
    only used without autograd.
    """
    return torch.cdist(x, y, compute_mode="donot_use_mm_for_euclid_dist")


def wide_dtype(like: Tensor) -> torch.dtype:
    """float64 where the device has it (per-point precomputations), else ``like``'s dtype."""
    return like.dtype if like.device.type == "mps" else torch.float64


def _pairwise_blocks(x: Tensor, y: Tensor, cand: Tensor, fn, width: int) -> Tensor:
    """``fn(x_q: (q, 1, D), y_q: (q, kk, D), q0, q1) -> (q, kk)`` over the gathered
    candidates ``y[cand]`` of ``x: (b, n, D)``, ``cand: (b, n, kk)``, in sub-blocks of about
    ``RERANK_ELEMS`` coordinates (``width`` per gathered row), so that the gathered rows stay
    in cache (4x faster than one large gather on a CPU); ``q0:q1`` are the sub-block's rows
    of the flattened ``(b * n, kk)`` candidates (for per-pair terms gathered beforehand)."""
    b, n, kk = cand.shape
    D = x.shape[-1]
    flat = (cand + torch.arange(b, device=cand.device).mul_(y.shape[1]).view(b, 1, 1)).view(-1, kk)
    xs, ys = x.reshape(b * n, 1, D), y.reshape(-1, D)
    step = max(1, RERANK_ELEMS // (kk * width))
    out = torch.empty(b * n, kk, dtype=x.dtype, device=x.device)
    for q0 in range(0, b * n, step):
        q1 = min(b * n, q0 + step)
        yc = ys.index_select(0, flat[q0:q1].reshape(-1)).view(q1 - q0, kk, D)
        out[q0:q1] = fn(xs[q0:q1], yc, q0, q1).view(q1 - q0, kk)
    return out.view(b, n, kk)


def _direct_norm_rows(x: Tensor, y: Tensor, q0: int, q1: int) -> Tensor:
    return direct_norm(x, y)


class Operands(ABC):
    """The detached operands of one search, ``x: (B, N, n)``, ``y: (B, M, n)``.

    Attributes:
        x, y: the points (work dtype, detached).
        xa, yaT: augmented coordinates ``(B, N, W)``, ``(B, W, M)``: ``bmm(xa, yaT)`` is a
            rigorous lower bound of the ranking score ``t`` of every pair, rounding included.
        u: the unit roundoff of the work dtype.
        pair_width: coordinates of the temporaries per pair of the exact scores (1 when
            fused), which sizes the blocks of :meth:`rows`.
    """

    x: Tensor
    y: Tensor
    xa: Tensor
    yaT: Tensor  # noqa: N815 (the transposed operand, as in the formulas)
    u: float
    pair_width: int = 1

    @abstractmethod
    def candidates(self, b0: int, b1: int, r0: int, r1: int, cand: Tensor) -> tuple[Tensor, Tensor]:
        """Exact scores of the query rows ``x[b0:b1, r0:r1]`` against their candidates
        ``cand: (b, n, kk)`` (indices into ``y``'s points): ``(t, aux)``, both ``(b, n, kk)``;
        ``aux`` is what :meth:`NeighbourRanking.distances` turns into distances."""

    @abstractmethod
    def rows(self, b: int, iq: Tensor) -> tuple[Tensor, Tensor]:
        """Exact scores of the query rows ``x[b, iq]`` against all ``M`` points of ``y[b]``:
        ``(t, aux)``, both ``(q, M)``."""

    @abstractmethod
    def certified(
        self, tk: Tensor, aux: Tensor, idx: Tensor, lbk: Tensor, b0: int, r0: int
    ) -> Tensor:
        """``(b, n)`` bool: the rows whose ``k`` best exact scores ``tk: (b, n, k)`` (with
        their ``aux`` and indices ``idx`` into ``y``, from the rows ``x[b0:, r0:]``) are
        certified by the largest candidate bound of ``lbk: (b, n, kk)`` (every point left
        out has ``t >= lb >= lbk.amax``), allowing for the rounding of the exact scores."""


class NeighbourRanking(ABC):
    """A model's kNN ranking: builds :class:`Operands` and the neighbours' distances.

    ``c`` is the curvature magnitude as a 0-d tensor (float64 where the device has it, so a
    fixed ``c`` such as 0.3 is not rounded to float32; it may require grad), ``None`` in flat
    space; the search uses it detached, :meth:`distances` as is.
    """

    def __init__(self, c: Tensor | None) -> None:
        self.c = c

    @abstractmethod
    def operands(self, x: Tensor, y: Tensor, invalid: Tensor | None = None) -> Operands:
        """The detached operands of a search of ``x: (B, N, n)`` against ``y: (B, M, n)``;
        ``invalid: (B, M)`` marks padding (never a neighbour)."""

    @abstractmethod
    def distances(self, x: Tensor, y: Tensor, idx: Tensor, aux: Tensor) -> Tensor:
        """Exact distances ``d(x_i, y_idx[i, j])``: ``x: (B, N, n)``, ``y: (B, M, n)``,
        ``idx, aux: (B, N, k)`` (``aux`` from the search) ``-> (B, N, k)``, differentiable in
        ``x``, ``y`` and ``c`` (recomputed from the gathered points where autograd needs it)."""

    def detached_c(self) -> Tensor | None:
        return None if self.c is None else self.c.detach()


def _needs_grad(*ts: Tensor | None) -> bool:
    return torch.is_grad_enabled() and any(t is not None and t.requires_grad for t in ts)


# --------------------------------------------------------------------------------------------
# the conformal ball and flat space
# --------------------------------------------------------------------------------------------


class ConformalOperands(Operands):
    """``t_j = w_j |x - y_j|^2`` (``w_j = 1 / L_{y_j}``, ``1`` flat). One batched matrix
    product of augmented coordinates (centred at the mean of ``y``) gives ``lb_j = w_j (|x|^2
    + |y_j|^2 - 2<x, y_j>) - 2 g0 W_j``, ``W_j = w_j (|x| + |y_j|)^2``, where ``g0 W_j`` bounds
    the rounding of the expanded form (``poincare._gram_error``). Exact scores from direct
    differences (one fused ``torch.cdist`` on the gathered candidates); ``aux = |x - y|``."""

    def __init__(self, x: Tensor, y: Tensor, c: Tensor | None) -> None:
        self.x, self.y = x, y
        dtype, D = x.dtype, x.shape[-1]
        self.u = torch.finfo(dtype).eps / 2
        g = 2.0 * P._gram_error(dtype, D)
        centre = y.mean(dim=1, keepdim=True)
        xc, yc = x - centre, y - centre
        nx = torch.linalg.vector_norm(xc, dim=-1, keepdim=True)  # (B, N, 1)
        ny = torch.linalg.vector_norm(yc, dim=-1, keepdim=True)  # (B, M, 1)
        if c is None:
            self.w = None
            w = torch.ones_like(ny)
        else:
            w = 1.0 / conformal(y, c.sqrt())  # (B, M, 1)
            self.w = w
        one = torch.ones_like(nx)
        self.xa = torch.cat([xc, nx * nx * (1 - g), one, nx], dim=-1)  # (B, N, D + 3)
        self.yaT = torch.cat(
            [-2.0 * w * yc, w, w * ny * ny * (1 - g), -2.0 * g * w * ny], dim=-1
        ).transpose(1, 2)  # (B, D + 3, M)

    def _score(self, dn: Tensor, w: Tensor | None) -> Tensor:
        sq = dn * dn
        return sq if w is None else sq * w

    def candidates(self, b0: int, b1: int, r0: int, r1: int, cand: Tensor) -> tuple[Tensor, Tensor]:
        x, y = self.x[b0:b1, r0:r1], self.y[b0:b1]
        dn = _pairwise_blocks(x, y, cand, _direct_norm_rows, x.shape[-1])
        w = None if self.w is None else gather_rows(self.w[b0:b1], cand).squeeze(-1)
        return self._score(dn, w), dn

    def rows(self, b: int, iq: Tensor) -> tuple[Tensor, Tensor]:
        dn = direct_norm(self.x[b, iq].unsqueeze(0), self.y[b : b + 1]).squeeze(0)
        w = None if self.w is None else self.w[b].view(1, -1)
        return self._score(dn, w), dn

    def certified(
        self, tk: Tensor, aux: Tensor, idx: Tensor, lbk: Tensor, b0: int, r0: int
    ) -> Tensor:
        # |x - y| from cdist and the weights are accurate to a few rounding steps: 8u
        return tk.amax(dim=-1) * (1 + 8 * self.u) <= lbk.amax(dim=-1)


class ConformalRanking(NeighbourRanking):
    """The ranking of :class:`~hypergeo.PoincareBall` (``c`` given) and of
    :class:`~hypergeo.Euclidean` (``c = None``): see :class:`ConformalOperands`."""

    def operands(self, x: Tensor, y: Tensor, invalid: Tensor | None = None) -> Operands:
        return ConformalOperands(x, y, self.detached_c())

    def distances(self, x: Tensor, y: Tensor, idx: Tensor, aux: Tensor) -> Tensor:
        """The ``asinh`` kernel of :mod:`hypergeo.poincare` on ``|x - y|`` (zero gradient at
        coincident points), with the conformal terms of :func:`conformal`."""
        dn = aux
        # |x - y| does not depend on c: a learnable curvature alone keeps the search's values
        if _needs_grad(x, y):
            dn = P._norm(x.unsqueeze(-2) - gather_rows(y, idx)).squeeze(-1)
        if self.c is None:
            return dn
        sqrt_c = self.c.sqrt()
        Ly = gather_rows(conformal(y, sqrt_c), idx).squeeze(-1)
        return P._dist_from_diff(dn, conformal(x, sqrt_c), Ly, sqrt_c)


# --------------------------------------------------------------------------------------------
# the hyperboloid
# --------------------------------------------------------------------------------------------


def _hyperboloid_terms(
    xs: Tensor, s: Tensor, wide: torch.dtype, centre: Tensor | None
) -> tuple[Tensor, ...]:
    """Per-point ``(n, S, E, 1/E, d, a, C, centre)`` of spatial parts ``xs: (B, N, D)``, in
    ``wide`` (float64 for lower-precision points): ``n = |x_s|``, ``S = s n = sinh(s r)``,
    ``E = S + C = e^{s r}``, the unit direction centred at ``centre`` (the mean direction if
    ``None``; the direction is 0 at the origin) ``d`` (in ``xs``'s dtype, rounded once from
    ``wide``), its norm ``a``, ``C = cosh(s r)``."""
    n = torch.linalg.vector_norm(xs, dim=-1, keepdim=True, dtype=wide)  # no wide copy
    S = s * n
    C = torch.sqrt(1.0 + S * S)
    E = S + C
    f = P._tiny(wide)
    inv = 1.0 / torch.where(n >= f, n, torch.full_like(n, math.inf))
    d = xs.to(wide, copy=True).mul_(inv)  # unit directions: one wide buffer, in place
    if centre is None:
        centre = d.mean(dim=1, keepdim=True)
    d.sub_(centre)
    a = torch.linalg.vector_norm(d, dim=-1, keepdim=True)
    return n, S, E, 1.0 / E, d.to(xs.dtype), a, C, centre


#: Query rows within this radial offset ``|rho_x - rho_0|`` take the centred radial form of
#: :class:`HyperboloidOperands` (its magnitude is below the relative form's 1 up to 0.75).
CENTRED_RADIUS = 0.75


def _radial_terms(alpha: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """``(p, q, P) = (expm1(alpha), expm1(-alpha), 4 sinh^2(alpha / 2))``, ``P = p + q``
    without its cancellation for small ``alpha``."""
    return torch.expm1(alpha), torch.expm1(-alpha), 4.0 * torch.sinh(0.5 * alpha).square()


class HyperboloidOperands(Operands):
    r"""``t = m^2 = sinh^2(s d / 2) = T_1 + T_2`` on the hyperboloid (spatial parts only).

    The per-point terms (``S``, ``E``, the radii ``rho = s r``, the centred unit direction
    ``d`` and its norm ``a``) are computed in float64 and rounded once; with ``g`` the
    rounding bound of the ``D + 11``-term product and of those roundings
    (``2 * poincare._gram_error(D + 8)``) the product gives ``lb = t - g B``, ``B`` the
    magnitude of the terms. The angular term is centred at the mean direction as the ball
    centres its coordinates: ``T_2 = (S_x S_y/4)(a_x^2 + a_y^2 - 2<d_x, d_y>)``, bounded by
    ``(S_x S_y/4)((1-g)(a_x^2 + a_y^2) - 2<d_x, d_y> - 2 g a_x a_y)``. The radial term
    ``T_1 = sinh^2((rho_x - rho_y)/2)`` has two forms, chosen per query row (the other
    form's columns are zero in that row):

    - *centred* at the median radius ``rho_0`` of ``y`` (rows with ``|rho_x - rho_0| <=
      0.75``): with ``alpha = rho - rho_0``, ``p = expm1(alpha)``, ``q = expm1(-alpha)``,
      ``P = p + q = 4 sinh^2(alpha/2)``, ``T_1 = (P_x + P_y + p_x q_y + q_x p_y)/4``,
      bounded by ``((1-g)(P_x + P_y) + p_x q_y + q_x p_y - g(|p_x|+|q_x|)(|p_y|+|q_y|))/4``:
      its error scales with the radial spread of the points about ``rho_0`` (a tight
      cluster, near the origin or far out, certifies, as on the ball);
    - *relative* elsewhere: ``T_1 = (E_x/E_y + E_y/E_x)/4 - 1/2`` (``E = e^rho``), bounded
      by ``(1-g)(E_x/E_y + E_y/E_x)/4 - (1+g)/2``: an error of ``g`` whatever the radii.

    ``xa = [S_x d_x, (1-g) S_x a_x^2/4, S_x/4, S_x a_x | o(1-g) E_x/4, o(1-g)/(4 E_x), o |
    n(1-g) P_x/4, n, n p_x/4, n q_x/4, -n g(|p_x|+|q_x|)/4]`` and ``ya = [-S_y d_y/2, S_y,
    (1-g) S_y a_y^2, -g S_y a_y/2 | 1/E_y, E_y, -(1+g)/2 | 1, (1-g) P_y/4, q_y, p_y,
    |p_y|+|q_y|]`` (``o = 1 - n`` selects the relative form). The exact scores come from
    the cancellation-free distance kernel of :mod:`hypergeo.lorentz` (``aux`` is its
    half-chord ``m``).

    Certificate: the re-rank kernel's ``m`` (:meth:`_half_chord`) is within ``K u (m + R)``
    of the exact value, ``R = s|x_s - y_s| / 2 = sqrt(m^2 + (C_x - C_y)^2 / 4)`` (``C =
    cosh(s r)``), with ``K = 2 (D + 16)``: the rounding of its ``D``-term sums (Higham's
    ``gamma_D``) and of about sixteen other steps, with a factor 2 (measured in float32 by
    ``benchmarks/accuracy_knn_lorentz.py``: at most ``1.9 u (m + R)`` for ``D`` in 2..256 and
    ``s r`` up to 30, over random, angular, nearly radial and near-coincident pairs and the
    origin). ``R`` exceeds ``m`` only for nearly radial pairs far out (``R <= C m``): there
    fewer rows certify and the rest are searched exhaustively.
    """

    def __init__(self, x: Tensor, y: Tensor, c: Tensor) -> None:
        self.x, self.y = x, y
        dtype = x.dtype
        D = x.shape[-1] - 1
        self.u = torch.finfo(dtype).eps / 2
        self.K = 2.0 * (D + 16)
        self.pair_width = 2 * D  # the re-rank's temporaries per gathered pair
        self.s = c.sqrt()
        g = 2.0 * P._gram_error(dtype, D + 8)
        wide = wide_dtype(x)
        s = self.s.to(wide)
        ny, Sy, Ey, iEy, dy, ay, Cy, centre = _hyperboloid_terms(y[..., 1:], s, wide, None)
        nx, Sx, Ex, iEx, dx, ax, Cx, _ = _hyperboloid_terms(x[..., 1:], s, wide, centre)
        self.Cx, self.Cy = Cx.to(dtype), Cy.to(dtype)  # (B, N, 1), (B, M, 1)
        # the re-rank kernel: per-point norms and radii s r = asinh(S) in float64 (where the
        # work dtype is narrower), the spatial parts contiguous
        self.fast = wide != dtype
        self.xs, self.ys = x, y  # full rows, sliced to the spatial part in the kernels
        rho_x, rho_y = torch.asinh(Sx), torch.asinh(Sy)  # (B, N, 1), (B, M, 1), wide
        if self.fast:
            self.nx, self.ny = nx.squeeze(-1), ny.squeeze(-1)  # (B, N), (B, M)
            self.rx, self.ry = rho_x.squeeze(-1), rho_y.squeeze(-1)
        rho0 = rho_y.median(dim=1, keepdim=True).values  # (B, 1, 1)
        px, qx, Px = _radial_terms(rho_x - rho0)
        py, qy, Py = _radial_terms(rho_y - rho0)
        centred = (rho_x - rho0).abs() <= CENTRED_RADIUS  # (B, N, 1)

        def low(*ts: Tensor) -> list[Tensor]:
            return [t.to(dtype) for t in ts]

        def on(mask: Tensor, *ts: Tensor) -> list[Tensor]:
            return [torch.where(mask, t, 0.0).to(dtype) for t in ts]

        one = torch.ones_like(Sx)
        Sx_, Sy_ = Sx.to(dtype), Sy.to(dtype)
        xcols = [
            Sx_ * dx,
            *low((1 - g) / 4 * Sx * ax * ax, Sx / 4, Sx * ax),
            *on(~centred, (1 - g) / 4 * Ex, (1 - g) / 4 * iEx, one),
            *on(centred, (1 - g) / 4 * Px, one, px / 4, qx / 4),
            *on(centred, (-0.25 * g) * (px.abs() + qx.abs())),
        ]
        self.xa = torch.cat(xcols, dim=-1)  # (B, N, D + 11)
        ycols = [
            (-0.5 * Sy_) * dy,
            *low(Sy, (1 - g) * Sy * ay * ay, (-0.5 * g) * Sy * ay, iEy, Ey),
            torch.full_like(Sy_, -(1 + g) / 2),
            *low(torch.ones_like(Sy), (1 - g) / 4 * Py, qy, py, py.abs() + qy.abs()),
        ]
        self.yaT = torch.cat(ycols, dim=-1).transpose(1, 2)  # (B, D + 11, M)

    def _half_chord(self, xs: Tensor, ys: Tensor, nx: Tensor, ny: Tensor, rx, ry) -> Tensor:
        """``m = sinh(s d / 2)`` of the points ``xs: (q, 1, D+1)``, ``ys: (q, m, D+1)`` (read
        from their spatial parts ``x_s``, ``y_s``) with their float64 spatial norms ``nx:
        (q, 1)``, ``ny: (q, m)`` and radii ``rx, ry = s r``: ``m^2 = sinh^2((rx - ry) / 2) +
        (s^2 / 4) (n_min / n_max) |v|^2`` with ``v = (x_s - y_s) + a x_s + b y_s = n_max (x_hat
        - y_hat)``, pivoted on the longer of the two (``a = (n_y - n_x) / n_x, b = 0`` if ``n_x
        <= n_y``, else ``a = 0, b = (n_y - n_x) / n_y``), so that ``(s^2/4)(n_min/n_max)|v|^2
        = S_x S_y sin^2(theta / 2)``. ``x_s - y_s`` is exact for close points (Sterbenz) and
        the coefficients come from the float64 norms, so ``v`` is accurate to ``u |x_s -
        y_s|`` and the factor ``sqrt(n_min / n_max) <= 1`` does not amplify it: the accuracy
        of :func:`hypergeo.lorentz.dist` (``lorentz._pair``, which gets ``n_y - n_x`` from dot
        products) in three passes over the gathered coordinates instead of eight."""
        xs, ys = xs[..., 1:], ys[..., 1:]
        f = P._tiny(nx.dtype)
        dn = ny - nx
        a = torch.where(dn > 0, dn / nx.clamp_min(f), 0.0).to(xs.dtype).unsqueeze(-1)
        b = torch.where(dn < 0, dn / ny.clamp_min(f), 0.0).to(xs.dtype).unsqueeze(-1)
        v = torch.sub(xs, ys).addcmul_(a, xs).addcmul_(b, ys)
        v2 = torch.linalg.vector_norm(v, dim=-1).to(nx.dtype).square_()
        t1 = torch.sinh(0.5 * (rx - ry))
        ratio = torch.minimum(nx, ny) / torch.maximum(nx, ny).clamp_min(f)
        half2 = (0.25 * self.s * self.s) * ratio * v2
        return torch.sqrt(t1 * t1 + half2).to(xs.dtype)

    def _kernel(self, xq: Tensor, yq: Tensor) -> Tensor:
        return L._pair(xq[..., 1:], yq[..., 1:], self.s).m.squeeze(-1)

    def candidates(self, b0: int, b1: int, r0: int, r1: int, cand: Tensor) -> tuple[Tensor, Tensor]:
        xs, ys = self.xs[b0:b1, r0:r1], self.ys[b0:b1]
        if not self.fast:
            m = _pairwise_blocks(
                xs, ys, cand, lambda a, b, q0, q1: self._kernel(a, b), 8 * xs.shape[-1]
            )
            return m * m, m
        b, n, kk = cand.shape
        nx = self.nx[b0:b1, r0:r1].reshape(b * n, 1)
        rx = self.rx[b0:b1, r0:r1].reshape(b * n, 1)
        ny = gather_rows(self.ny[b0:b1].unsqueeze(-1), cand).view(b * n, kk)
        ry = gather_rows(self.ry[b0:b1].unsqueeze(-1), cand).view(b * n, kk)

        def fn(xq: Tensor, yq: Tensor, q0: int, q1: int) -> Tensor:
            return self._half_chord(xq, yq, nx[q0:q1], ny[q0:q1], rx[q0:q1], ry[q0:q1])

        m = _pairwise_blocks(xs, ys, cand, fn, self.pair_width)
        return m * m, m

    def rows(self, b: int, iq: Tensor) -> tuple[Tensor, Tensor]:
        xq, ys = self.xs[b, iq].unsqueeze(1), self.ys[b].unsqueeze(0)
        if not self.fast:
            m = self._kernel(xq, ys)
        else:
            nx, rx = self.nx[b, iq].unsqueeze(1), self.rx[b, iq].unsqueeze(1)
            m = self._half_chord(xq, ys, nx, self.ny[b : b + 1], rx, self.ry[b : b + 1])
        return m * m, m

    def certified(
        self, tk: Tensor, aux: Tensor, idx: Tensor, lbk: Tensor, b0: int, r0: int
    ) -> Tensor:
        b, n, _ = idx.shape
        Cx = self.Cx[b0 : b0 + b, r0 : r0 + n]  # (b, n, 1)
        Cy = gather_rows(self.Cy[b0 : b0 + b], idx).squeeze(-1)  # (b, n, k)
        m = aux
        R = torch.sqrt(m * m + 0.25 * (Cx - Cy).square())
        hi = m + (self.K * self.u) * (m + R)  # >= the exact m; inf/NaN fail the test
        return (hi * hi).amax(dim=-1) <= lbk.amax(dim=-1)


class HyperboloidRanking(NeighbourRanking):
    """The ranking of :class:`~hypergeo.Lorentz`: see :class:`HyperboloidOperands`."""

    def operands(self, x: Tensor, y: Tensor, invalid: Tensor | None = None) -> Operands:
        return HyperboloidOperands(x, y, self.detached_c())

    def distances(self, x: Tensor, y: Tensor, idx: Tensor, aux: Tensor) -> Tensor:
        """``(2/s) asinh(m)`` with the search's half-chords ``m``, or the distance kernel of
        :func:`hypergeo.lorentz.dist` on the gathered points where autograd needs it."""
        assert self.c is not None
        if _needs_grad(x, y, self.c):
            return L._dist(x.unsqueeze(-2), gather_rows(y, idx), self.c)
        s = self.c.sqrt()
        return 2.0 / s * torch.asinh(aux)
