r"""What the models' fused autograd Functions share (``hypergeo/manifolds/{ball,lorentz}/``).

A fused Function computes a per-point chain (``exp_0``, ``log_0``, the bias step, the
midpoint's or the centroid's steps) with a closed-form backward over per-row scalars. Here:
when they apply (:func:`fusable`), the one-pass inner product they use (:func:`dot`), the
eager fallback of a differentiable backward (:func:`eager_vjp`), the row blocks they run in
on large inputs (:func:`by_rows`) and the Function of every map of the form ``out = phi(|x|)
x`` (:class:`Radial`, given a model's :class:`RadialForm`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import torch
from torch import Tensor

__all__ = ["ROW_BLOCK_ELEMS", "Radial", "RadialForm", "by_rows", "dot", "eager_vjp", "fusable"]

#: Elements of the widest row-shaped tensor per block of :func:`by_rows` (4 MiB of float32).
#: A chain over a large input allocates each temporary at full size, and on Linux / glibc a
#: buffer above 32 MiB is a fresh ``mmap`` whose pages fault in at first touch: measured on
#: the CPU box, ``a * b`` for ``(1e6, 16)`` float32 took 48 ms into a new tensor against 5.5
#: ms into an existing one. In blocks, the temporaries are small and reused from the heap;
#: only the outputs are allocated at full size, once. Inputs up to this size (every DHANet
#: layer, HGCN's graphs) run in one call. 2^18 and 2^20 measured alike on 1e6 x 16 points;
#: 2^16 and 2^22 slower.
ROW_BLOCK_ELEMS = 2**20


def fusable(c: Tensor, *tensors: Tensor) -> bool:
    """Whether the fused Functions apply: the curvature needs no gradient and the inputs are
    floating point (half precision included: the same formulas run in the input's dtype)."""
    return not c.requires_grad and all(t.is_floating_point() for t in tensors)


def dot(a: Tensor, b: Tensor) -> Tensor:
    """``<a, b>`` over the last axis, keepdim (one fused reduction)."""
    return torch.linalg.vecdot(a, b).unsqueeze(-1)


def eager_vjp(
    eager: Callable[..., Tensor], inputs: tuple[Tensor, ...], needs: tuple[bool, ...], g: Tensor
) -> tuple[Tensor | None, ...]:
    """The backward of a fused Function as autograd through its ``eager`` form, for a
    backward that is itself differentiable (``create_graph=True``: double backward, Hessian-
    vector products). The closed-form backwards work on per-row scalars saved without a
    graph, so their own derivatives would be wrong; every Function here takes this path when
    its backward runs with grad mode on. ``inputs`` are the Function's saved inputs (the
    graph's own tensors), ``needs`` its ``ctx.needs_input_grad``; ``None`` where not needed."""
    with torch.enable_grad():
        args = tuple(t if n else t.detach() for t, n in zip(inputs, needs, strict=False))
        args += inputs[len(needs) :]
        out = eager(*args)
        wanted = [a for a, n in zip(args, needs, strict=False) if n]
        grads = iter(torch.autograd.grad(out, wanted, g, create_graph=True, allow_unused=True))
    return tuple(next(grads) if n else None for n in needs)


def by_rows(
    fn: Callable[..., tuple[Tensor, ...]],
    rowed: Sequence[Tensor],
    *shared: object,
    reduced: int = 0,
) -> tuple[Tensor, ...]:
    """``fn(*rowed, *shared)`` computed on blocks of rows, for a ``fn`` whose every output
    row depends only on the same rows of ``rowed`` (a per-point chain).

    ``rowed``: tensors ``(..., w_i)`` of one leading shape; ``fn`` returns tensors ``(...,
    w_o)`` of that leading shape, then ``reduced`` sums over its rows (any shape). With more
    than :data:`ROW_BLOCK_ELEMS` elements in the widest row-shaped tensor, ``fn`` runs on
    row blocks of the flattened ``(R, w)`` inputs, its row outputs are written into tensors
    allocated once and its sums added up; otherwise (when the leading shapes differ, a
    broadcast, and off the CPU, where the caching allocator reuses its buffers) it is one
    call. The same operations on the same rows either way: the values are one call's,
    except the sums' order of addition."""
    lead = rowed[0].shape[:-1]
    width = max(t.shape[-1] for t in rowed)
    n = rowed[0].numel() // max(1, rowed[0].shape[-1])
    step = max(1, ROW_BLOCK_ELEMS // max(1, width))
    if n <= step or rowed[0].device.type != "cpu" or any(t.shape[:-1] != lead for t in rowed):
        return fn(*rowed, *shared)
    flat = [t.reshape(n, t.shape[-1]) for t in rowed]
    outs: list[Tensor] = []
    for r0 in range(0, n, step):
        part = fn(*(t[r0 : r0 + step] for t in flat), *shared)
        n_rows = len(part) - reduced
        if not outs:
            outs = [p.new_empty(n, p.shape[-1]) for p in part[:n_rows]]
            outs += [p.clone() for p in part[n_rows:]]
        else:
            for o, p in zip(outs[n_rows:], part[n_rows:], strict=True):
                o += p
        for o, p in zip(outs[:n_rows], part[:n_rows], strict=True):
            o[r0 : r0 + step] = p
    n_rows = len(outs) - reduced
    return tuple(o.view(*lead, o.shape[-1]) for o in outs[:n_rows]) + tuple(outs[n_rows:])


# --- exp_0 and log_0: out = phi(|x|) x ---------------------------------------------------------
#
# d(phi(|x|) x) = phi dx + (phi'(|x|) / |x|) <dx, x> x, and phi' / |x| = (psi - phi) / |x|^2
# with psi the derivative of phi(|x|) |x| in |x|: sech^2(r) for exp_0, 1 / (1 - r^2) for log_0
# (r = s|x|). Near 0, psi - phi ~ r^2 cancels to an absolute error of eps, which the factor
# <dx, x> x / |x|^2 keeps at eps |dx|: the gradient is exact to rounding without a series.


class RadialForm(NamedTuple):
    """A map ``out = phi(|x|) x`` for :class:`Radial`: ``compute(x, c) -> (out, phi, slope,
    |x|)`` with ``slope = (psi - phi) / |x|`` (``psi`` the derivative of ``phi(|x|) |x|``
    in ``|x|``) and its eager form ``eager(x, c) -> out`` (a differentiable backward's)."""

    compute: Callable[[Tensor, Tensor], tuple[Tensor, Tensor, Tensor, Tensor]]
    eager: Callable[[Tensor, Tensor], Tensor]


class Radial(torch.autograd.Function):
    """``out = phi(|x|) x`` of a :class:`RadialForm` with the closed-form backward ``phi g +
    slope <g, x> x / |x|``; ``x: (..., D)``, ``c`` the curvature (no gradient)."""

    @staticmethod
    def forward(ctx: Any, x: Tensor, c: Tensor, form: RadialForm) -> Tensor:  # type: ignore[override]
        # one output: the backward's per-row scalars are saved, not returned
        out, phi, slope, n = by_rows(form.compute, (x,), c)
        ctx.save_for_backward(x, phi, slope, n)
        ctx.c, ctx.form = c, form
        return out

    @staticmethod
    def backward(ctx: Any, g: Tensor, *_: Tensor) -> tuple[Tensor | None, None, None]:  # type: ignore[override]
        x, phi, slope, n = ctx.saved_tensors
        if g is None:
            return None, None, None
        if torch.is_grad_enabled():  # a differentiable backward: through the eager form
            (gx,) = eager_vjp(ctx.form.eager, (x, ctx.c), ctx.needs_input_grad[:1], g)
        else:
            (gx,) = by_rows(_radial_backward, (g, x, phi, slope, n))
        return gx, None, None


def _radial_backward(g: Tensor, x: Tensor, phi: Tensor, slope: Tensor, n: Tensor) -> tuple[Tensor]:
    return (torch.addcmul(phi * g, slope * (dot(g, x) / n), x),)
