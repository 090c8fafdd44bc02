"""Adam's second moment, shared by the models' fused row kernels (``ball/rows.py``,
``lorentz/rows.py``) and the optimisers' generic path (public-internal).

One function: the running average of the squared Riemannian gradient norm, its AMSGrad
maximum and the step's denominator, written once so that every Riemannian Adam rounds them
alike (the first moment and the step differ per model and stay with each kernel).
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["adam_denominator"]


def adam_denominator(
    v: Tensor,
    vmax: Tensor | None,
    sq: Tensor,
    *,
    beta2: float,
    eps: float,
    bias_correction2: float,
    sq_factor: Tensor | None = None,
    sq_scale: float = 1.0,
) -> Tensor:
    """In place ``v <- beta2 v + (1 - beta2) w`` and (AMSGrad) ``vmax <- max(vmax, v)``;
    returns ``sqrt(v_hat / bias_correction2) + eps``, ``v_hat = vmax`` or ``v``.

    ``w = sq_scale * sq`` (one ``add_``), or ``w = sq_scale * sq * sq_factor`` (one
    ``addcmul_``) when ``sq_factor`` is given: the ball's ``|r|_x^2 = (L_x / 2)^2 |g|^2``
    without forming it. Shapes: ``v``, ``vmax`` and the returned denominator alike (``(R, 1)``
    for the row kernels, the parameter's for the generic path); ``sq`` and ``sq_factor``
    broadcast to them. The denominator is a new tensor; ``v`` and ``vmax`` are the state.
    """
    weight = sq_scale * (1.0 - beta2)
    if sq_factor is None:
        v.mul_(beta2).add_(sq, alpha=weight)
    else:
        v.mul_(beta2).addcmul_(sq, sq_factor, value=weight)
    second = v
    if vmax is not None:
        torch.maximum(vmax, v, out=vmax)
        second = vmax
    return second.div(bias_correction2).sqrt_().add_(eps)
