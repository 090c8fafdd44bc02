"""Shared pieces of the Riemannian optimisers: which manifold a parameter is on, one move."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal

import torch
from torch import Tensor

from ..manifolds import Manifold
from .parameter import ManifoldParameter

Update = Literal["expmap", "retr"]
UPDATES = ("expmap", "retr")


def curved_manifold(p: Tensor) -> Manifold | None:
    """The manifold of ``p`` if it is curved; ``None`` for plain and flat parameters."""
    if isinstance(p, ManifoldParameter) and not p.manifold.is_flat:
        return p.manifold
    return None


def check_update(update: str) -> None:
    """Raise ``ValueError`` unless ``update`` names a supported update rule."""
    if update not in UPDATES:
        raise ValueError(f"update must be one of {UPDATES}, got {update!r}")


def move(
    manifold: Manifold, x: Tensor, u: Tensor, v: Tensor | None, update: str
) -> tuple[Tensor, Tensor | None]:
    """Step from ``x`` along the tangent vector ``u`` and transport ``v`` to the new point.

    ``update="expmap"``: ``y = exp_x(u)``; ``update="retr"``: the first-order retraction
    ``y = project(x + u)`` (geoopt's choice). ``v`` is parallel-transported ``x -> y``,
    ``P(v) = gyr[y, -x] v lambda_x / lambda_y``. ``x, u, v: (..., D)``.

    Guard: for two points within a few rounding steps of the boundary (reachable in float32
    with huge steps) the gyration's denominator ``1 - 2c<x,y> + c^2|x|^2|y|^2`` cancels to 0;
    rows whose transport is not finite then fall back to the gyration-free
    ``v lambda_x / lambda_y`` (exact when ``x``, ``y`` and the origin are collinear).
    """
    y = manifold.expmap(x, u) if update == "expmap" else manifold.project(x + u)
    if v is None:
        return y, None
    v_new = manifold.transp(x, y, v)
    fallback = v * (manifold.lambda_x(x, keepdim=True) / manifold.lambda_x(y, keepdim=True))
    finite = torch.isfinite(v_new).all(dim=-1, keepdim=True)
    return y, torch.where(finite, v_new, fallback)


class RiemannianOptimizer(torch.optim.Optimizer):
    """Base of the Riemannian optimisers: the ``step`` loop over parameters with gradients.

    Subclasses implement ``_step_param(p, group)`` for one parameter (its manifold, if any,
    from :func:`curved_manifold`).
    """

    @torch.no_grad()
    def step(self, closure: Callable[[], Tensor] | None = None) -> Tensor | None:
        """Perform one optimisation step; ``closure`` re-evaluates the loss (optional)."""
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            for p in group["params"]:
                if p.grad is None:
                    continue
                if p.grad.is_sparse:
                    raise ValueError(f"{type(self).__name__} does not support sparse gradients")
                self._step_param(p, group)
        return loss

    def _step_param(self, p: Tensor, group: dict[str, Any]) -> None:
        raise NotImplementedError
