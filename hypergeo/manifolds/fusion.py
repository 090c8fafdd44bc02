r"""What the models' fused autograd Functions share (``hypergeo/manifolds/{ball,lorentz}/``).

A fused Function computes a per-point chain (``exp_0``, ``log_0``, the bias step, the
midpoint's or the centroid's steps) with a closed-form backward over per-row scalars. Here:
when they apply (:func:`fusable`), the one-pass inner product they use (:func:`dot`), the
eager fallback of a differentiable backward (:func:`eager_vjp`) and the Function of every map
of the form ``out = phi(|x|) x`` (:class:`Radial`, given a model's :class:`RadialForm`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import torch
from torch import Tensor

__all__ = ["Radial", "RadialForm", "dot", "eager_vjp", "fusable"]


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
        out, phi, slope, n = form.compute(x, c)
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
            gx = torch.addcmul(phi * g, slope * (dot(g, x) / n), x)
        return gx, None, None
