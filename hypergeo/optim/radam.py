"""Riemannian Adam (Bécigneul & Ganea, ICLR 2019) on hypergeo manifolds."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch
from torch import Tensor

from ._common import RiemannianOptimizer, check_update, curved_manifold, move

__all__ = ["RiemannianAdam"]


class RiemannianAdam(RiemannianOptimizer):
    r"""Adam with Riemannian gradients on :class:`ManifoldParameter` and plain Adam elsewhere.

    For a parameter ``x`` on a curved manifold (rows of shape ``(..., D)``), with the
    Euclidean gradient ``g`` (plus ``weight_decay * x``, an L2 term on the coordinates):

    .. math::
        r = \operatorname{grad}_R = g / \lambda_x^2, \quad
        m \leftarrow \beta_1 \tau + (1 - \beta_1) r, \quad
        v \leftarrow \beta_2 v + (1 - \beta_2) \|r\|_x^2, \\
        x' = \operatorname{Exp}_x\Big(-\eta \frac{m / (1 - \beta_1^t)}
            {\sqrt{v / (1 - \beta_2^t)} + \epsilon}\Big), \quad
        \tau = P_{x \to x'}(m),

    where ``tau`` is the first moment parallel-transported to the new point and ``v`` is one
    scalar per point (the squared Riemannian norm, as in Bécigneul & Ganea, *Riemannian
    Adaptive Optimization Methods*, ICLR 2019, and geoopt). ``update="retr"`` replaces
    ``Exp_x(u)`` by the retraction ``project(x + u)``; this is exactly geoopt 0.5.1's
    ``RiemannianAdam``. Plain parameters (and learnable curvatures) and parameters on
    :class:`~hypergeo.Euclidean` follow ``torch.optim.Adam`` exactly.

    Args:
        params: parameters or parameter groups.
        lr: learning rate. Default ``1e-3``.
        betas: coefficients of the running averages. Default ``(0.9, 0.999)``.
        eps: added to the denominator. Default ``1e-8``.
        weight_decay: L2 penalty added to the Euclidean gradient. Default ``0``.
        amsgrad: use the AMSGrad maximum of the second moments. Default ``False``.
        update: ``"expmap"`` (exponential map) or ``"retr"`` (retraction). Default
            ``"expmap"``.
    """

    def __init__(
        self,
        params: Iterable[Tensor] | Iterable[dict[str, Any]],
        lr: float = 1e-3,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
        weight_decay: float = 0.0,
        amsgrad: bool = False,
        update: str = "expmap",
    ) -> None:
        if not lr >= 0.0:
            raise ValueError(f"lr must be >= 0, got {lr}")
        if not eps >= 0.0:
            raise ValueError(f"eps must be >= 0, got {eps}")
        for i, beta in enumerate(betas):
            if not 0.0 <= beta < 1.0:
                raise ValueError(f"betas[{i}] must be in [0, 1), got {beta}")
        if not weight_decay >= 0.0:
            raise ValueError(f"weight_decay must be >= 0, got {weight_decay}")
        check_update(update)
        defaults = dict(
            lr=lr,
            betas=tuple(betas),
            eps=eps,
            weight_decay=weight_decay,
            amsgrad=amsgrad,
            update=update,
        )
        super().__init__(params, defaults)

    def _step_param(self, p: Tensor, group: dict[str, Any]) -> None:
        beta1, beta2 = group["betas"]
        lr, eps, wd, amsgrad = group["lr"], group["eps"], group["weight_decay"], group["amsgrad"]
        manifold = curved_manifold(p)
        state = self.state[p]
        if len(state) == 0:
            state["step"] = 0
            state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
            sq_shape = p.shape if manifold is None else (*p.shape[:-1], 1)
            state["exp_avg_sq"] = torch.zeros(sq_shape, dtype=p.dtype, device=p.device)
            if amsgrad:
                state["max_exp_avg_sq"] = torch.zeros_like(state["exp_avg_sq"])
        state["step"] += 1
        step = state["step"]
        exp_avg, exp_avg_sq = state["exp_avg"], state["exp_avg_sq"]
        grad = p.grad if wd == 0 else p.grad.add(p, alpha=wd)
        bias_correction1 = 1 - beta1**step
        bias_correction2 = 1 - beta2**step

        if manifold is None:  # torch.optim.Adam, operation for operation
            exp_avg.lerp_(grad, 1 - beta1)
            exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
            second = exp_avg_sq
            if amsgrad:
                torch.maximum(state["max_exp_avg_sq"], exp_avg_sq, out=state["max_exp_avg_sq"])
                second = state["max_exp_avg_sq"]
            denom = (second.sqrt() / bias_correction2**0.5).add_(eps)
            p.addcdiv_(exp_avg, denom, value=-lr / bias_correction1)
            return

        rgrad = manifold.egrad2rgrad(p, grad)
        exp_avg.mul_(beta1).add_(rgrad, alpha=1 - beta1)
        exp_avg_sq.mul_(beta2).add_(manifold.inner(p, rgrad, rgrad, keepdim=True), alpha=1 - beta2)
        second = exp_avg_sq
        if amsgrad:
            torch.maximum(state["max_exp_avg_sq"], exp_avg_sq, out=state["max_exp_avg_sq"])
            second = state["max_exp_avg_sq"]
        denom = second.div(bias_correction2).sqrt_().add_(eps)
        direction = exp_avg.div(bias_correction1) / denom
        new_p, new_exp_avg = move(manifold, p.detach(), -lr * direction, exp_avg, group["update"])
        p.copy_(new_p)
        exp_avg.copy_(new_exp_avg)
