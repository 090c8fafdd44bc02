r"""Elementary numerics shared by the models (public-internal: for code that implements a
model, a kernel or the search; users call the models' functions instead).

Safe norms with the right gradient at zero, the rounding bound of an expanded squared
distance, full-precision float32 matrix products, pairwise distances without cancellation,
and row gathers. Each model's functional module (:mod:`hypergeo.poincare`,
:mod:`hypergeo.lorentz`, ...) builds on these; none of them depends on a model.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import torch
from torch import Tensor

from . import validation as V

__all__ = [
    "BLOCK_ELEMS",
    "FLOAT32_GAIN",
    "RERANK_ELEMS",
    "direct_norm",
    "dot",
    "full_precision_matmul",
    "gather_rows",
    "gram_error",
    "norm",
    "pairwise_blocks",
    "pairwise_diff_norm",
    "safe_norm",
    "sq",
    "tiny",
    "wide_dtype",
]

#: Elements per temporary block (rows x columns or rows x features) of the pairwise kernels.
BLOCK_ELEMS = 2**23
#: Coordinates per sub-block of the exact re-rank (4 MiB of float32: within a CPU's last-level
#: cache; 1 MiB blocks measured 10-20% slower at DHANet sizes, from the Python loop).
RERANK_ELEMS = 2**20
#: Largest factor by which a one-product midpoint's cancelling shortcut may amplify its float32
#: sums' own relative rounding before the sums are widened to float64 (the float32 tier of
#: :func:`hypergeo.manifolds.ball.kernels.midpoint_tiers` and
#: :func:`hypergeo.manifolds.lorentz.kernels.centroid_tiers`; docs/numerics.md).
FLOAT32_GAIN = 8.0


def tiny(dtype: torch.dtype) -> float:
    """Smallest norm treated as non-zero: sqrt of the smallest normal (1e-19 in float32)."""
    return math.sqrt(torch.finfo(dtype).tiny)


def norm(x: Tensor) -> Tensor:
    """``|x|`` over the last axis, keepdim, clamped away from 0 (gradient 0 at the origin)."""
    return torch.linalg.vector_norm(x, dim=-1, keepdim=True).clamp_min(tiny(x.dtype))


def safe_norm(x: Tensor) -> Tensor:
    """``|x|`` (keepdim, unclamped) without overflow for huge ambient or tangent inputs: the
    squares are summed in float64 for lower precisions; in float64 rows whose sum of squares
    overflows are rescaled by their largest entry (``torch.linalg.vector_norm`` does not)."""
    if x.dtype != torch.float64 and x.device.type != "mps":
        n = torch.linalg.vector_norm(x, dim=-1, keepdim=True, dtype=torch.float64)
        return n.clamp(max=torch.finfo(x.dtype).max).to(x.dtype)
    n = torch.linalg.vector_norm(x, dim=-1, keepdim=True)
    top = x.abs().amax(dim=-1, keepdim=True).clamp_min(torch.finfo(x.dtype).tiny)
    rescaled = top * torch.linalg.vector_norm(x / top, dim=-1, keepdim=True)
    return torch.where(torch.isinf(n), rescaled, n)


def sq(x: Tensor) -> Tensor:
    """``|x|^2`` over the last axis, keepdim."""
    return (x * x).sum(dim=-1, keepdim=True)


def dot(x: Tensor, y: Tensor) -> Tensor:
    """``<x, y>`` over the last axis, keepdim."""
    return (x * y).sum(dim=-1, keepdim=True)


def wide_dtype(like: Tensor) -> torch.dtype:
    """float64 where the device has it (per-point precomputations), else ``like``'s dtype."""
    return like.dtype if like.device.type == "mps" else torch.float64


@contextmanager
def full_precision_matmul() -> Iterator[None]:
    """Run float32 matrix products in full float32 (no TF32 / bfloat16), then restore.

    Inside ``torch.compile`` the global precision setting cannot change: the user's applies.
    """
    if not V.eager():
        yield
        return
    previous = torch.get_float32_matmul_precision()
    if previous == "highest":
        yield
        return
    torch.set_float32_matmul_precision("highest")
    try:
        yield
    finally:
        torch.set_float32_matmul_precision(previous)


def gram_error(dtype: torch.dtype, d: int) -> float:
    """``g`` with ``|fl(|x|^2 + |y|^2 - 2<x, y>) - |x - y|^2| <= g (|x| + |y|)^2``.

    The dot-product bound ``gamma_n = n u`` (Higham, *Accuracy and Stability of Numerical
    Algorithms*, Thm 3.5) for the ``D + 3`` terms of an augmented product, the rounding of the
    norms, of the centring and of the weights, with a safety factor 2; ``u = eps / 2``.
    """
    return 4.0 * (d + 8) * (torch.finfo(dtype).eps / 2)


def pairwise_diff_norm(x: Tensor, y: Tensor) -> Tensor:
    """``|x_i - y_j|`` for ``x: (..., N, D)``, ``y: (..., M, D)`` -> ``(..., N, M)``.

    One matrix product on coordinates centred at the mean of ``y``; the pairs whose rounding
    bound ``g (|x_i| + |y_j|)^2`` is not below ``sqrt(u) |x_i - y_j|^2`` (``u = eps / 2``:
    close pairs, the diagonal of ``x`` against itself) are recomputed from direct
    differences. So no entry has a relative error above ``sqrt(u) / 2`` (``1.2e-4`` in
    float32, ``5e-9`` in float64) even in the worst case, there is no cancellation, and the
    gradient at coincident points is zero, not NaN. Inside ``torch.compile`` (no
    data-dependent selection of the close pairs) every pair comes from direct differences:
    exact, in ``O(N M D)`` memory.
    """
    if not V.eager():
        return norm(x.unsqueeze(-2) - y.unsqueeze(-3)).squeeze(-1)
    centre = y.detach().mean(dim=-2, keepdim=True)
    xc, yc = x - centre, y - centre
    nx2, ny2 = sq(xc), sq(yc)
    xa = torch.cat([xc, nx2, torch.ones_like(nx2)], dim=-1)
    ya = torch.cat([-2.0 * yc, torch.ones_like(ny2), ny2], dim=-1)
    with full_precision_matmul():
        s2 = torch.matmul(xa, ya.transpose(-1, -2))
    with torch.no_grad():
        g = gram_error(x.dtype, x.shape[-1]) / math.sqrt(torch.finfo(x.dtype).eps / 2)
        bound = (nx2.sqrt() + ny2.sqrt().transpose(-1, -2)).square_().mul_(g)
        where = (s2.detach() <= bound).nonzero(as_tuple=True)
    out = s2.clamp_min(torch.finfo(x.dtype).tiny).sqrt()
    if where[0].numel() == 0:
        return out
    batch = s2.shape[:-2]
    xe = x.expand(*batch, *x.shape[-2:])
    ye = y.expand(*batch, *y.shape[-2:])
    step = max(1, BLOCK_ELEMS // max(1, x.shape[-1]))
    parts = []
    for s in range(0, where[0].numel(), step):
        sel = tuple(w[s : s + step] for w in where)
        diff = xe[(*sel[:-1],)] - ye[(*sel[:-2], sel[-1])]
        parts.append(norm(diff).squeeze(-1))
    return out.index_put(where, torch.cat(parts))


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


def direct_norm(x: Tensor, y: Tensor) -> Tensor:
    """``|x_i - y_j|`` from direct differences, fused (no ``(..., N, M, D)`` temporary).

    ``x: (B, N, D)``, ``y: (B, M, D) -> (B, N, M)``; not differentiable at ``x_i = y_j``, so
    only used without autograd.
    """
    return torch.cdist(x, y, compute_mode="donot_use_mm_for_euclid_dist")


def pairwise_blocks(
    x: Tensor,
    y: Tensor,
    cand: Tensor,
    fn: Callable[[Tensor, Tensor, int, int], Tensor],
    width: int,
) -> Tensor:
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
