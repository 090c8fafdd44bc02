"""Riemannian SGD (Bonnabel, IEEE TAC 2013) with momentum transported along the steps."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import torch
from torch import Tensor

from ._common import RiemannianOptimizer, check_update, curved_manifold, move

__all__ = ["RiemannianSGD"]


class RiemannianSGD(RiemannianOptimizer):
    r"""SGD with Riemannian gradients on :class:`ManifoldParameter` and plain SGD elsewhere.

    For a parameter ``x`` on a curved manifold with Euclidean gradient ``g`` (plus
    ``weight_decay * x``):

    .. math::
        r = g / \lambda_x^2, \quad
        b \leftarrow \mu \tau + (1 - \text{dampening}) r \ (b = r \text{ at the first step}),
        \quad d = r + \mu b \text{ (Nesterov) or } b, \\
        x' = \operatorname{Exp}_x(-\eta d), \quad \tau = P_{x \to x'}(b).

    The momentum buffer follows ``torch.optim.SGD`` (a copy of the first gradient, no
    dampening on that step) and is parallel-transported to each new point.
    ``update="retr"`` uses the retraction ``project(x + u)`` instead of ``Exp_x`` (geoopt's
    choice). Plain parameters, learnable curvatures and parameters on
    :class:`~hypergeo.Euclidean` follow ``torch.optim.SGD`` exactly.

    Args:
        params: parameters or parameter groups.
        lr: learning rate (required).
        momentum: momentum factor. Default ``0``.
        dampening: dampening of the momentum. Default ``0``.
        weight_decay: L2 penalty added to the Euclidean gradient. Default ``0``.
        nesterov: Nesterov momentum (needs ``momentum > 0`` and ``dampening == 0``).
            Default ``False``.
        update: ``"expmap"`` or ``"retr"``. Default ``"expmap"``.
    """

    def __init__(
        self,
        params: Iterable[Tensor] | Iterable[dict[str, Any]],
        lr: float,
        momentum: float = 0.0,
        dampening: float = 0.0,
        weight_decay: float = 0.0,
        nesterov: bool = False,
        update: str = "expmap",
    ) -> None:
        if not lr >= 0.0:
            raise ValueError(f"lr must be >= 0, got {lr}")
        if not momentum >= 0.0:
            raise ValueError(f"momentum must be >= 0, got {momentum}")
        if not weight_decay >= 0.0:
            raise ValueError(f"weight_decay must be >= 0, got {weight_decay}")
        if nesterov and (momentum <= 0 or dampening != 0):
            raise ValueError(
                f"nesterov=True needs momentum > 0 and dampening == 0, got momentum={momentum}, "
                f"dampening={dampening}"
            )
        check_update(update)
        defaults = dict(
            lr=lr,
            momentum=momentum,
            dampening=dampening,
            weight_decay=weight_decay,
            nesterov=nesterov,
            update=update,
        )
        super().__init__(params, defaults)

    def _step_param(self, p: Tensor, group: dict[str, Any]) -> None:
        lr, momentum, dampening = group["lr"], group["momentum"], group["dampening"]
        wd, nesterov = group["weight_decay"], group["nesterov"]
        manifold = curved_manifold(p)
        state = self.state[p]
        grad = p.grad if wd == 0 else p.grad.add(p, alpha=wd)
        if manifold is not None:
            grad = manifold.egrad2rgrad(p, grad)
        buf = None
        if momentum != 0:
            buf = state.get("momentum_buffer")
            if buf is None:
                buf = torch.clone(grad).detach()
                state["momentum_buffer"] = buf
            else:
                buf.mul_(momentum).add_(grad, alpha=1 - dampening)
            grad = grad.add(buf, alpha=momentum) if nesterov else buf
        if manifold is None:  # torch.optim.SGD, operation for operation
            p.add_(grad, alpha=-lr)
            return
        new_p, new_buf = move(manifold, p.detach(), -lr * grad, buf, group["update"])
        p.copy_(new_p)
        if buf is not None and new_buf is not None:
            buf.copy_(new_buf)
