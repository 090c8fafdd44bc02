"""hypergeo parameters given to another library's Riemannian optimiser (geoopt).

geoopt's optimisers read a manifold only from geoopt's own ``ManifoldParameter`` /
``ManifoldTensor``; every other tensor gets geoopt's ``Euclidean()``. A hypergeo
:class:`~hypergeo.optim.ManifoldParameter` on the ball would therefore take a plain
Euclidean step there, silently. hypergeo cannot change geoopt, but torch runs global
optimiser step pre-hooks for every optimiser (``register_optimizer_step_pre_hook``), so
importing :mod:`hypergeo.optim` registers one that refuses that step with a clear error.
Other optimisers (``torch.optim.*``) are left alone: they are Euclidean by design.
"""

from __future__ import annotations

from typing import Any

import torch
from torch.optim.optimizer import register_optimizer_step_pre_hook

from .parameter import ManifoldParameter

__all__ = ["refuse_geoopt_step"]


def refuse_geoopt_step(optimizer: torch.optim.Optimizer, args: Any, kwargs: Any) -> None:
    """Step pre-hook: ``ValueError`` if a geoopt optimiser holds a curved hypergeo parameter."""
    if not type(optimizer).__module__.startswith("geoopt"):
        return
    for gi, group in enumerate(optimizer.param_groups):
        for i, p in enumerate(group["params"]):
            if isinstance(p, ManifoldParameter) and not p.manifold.is_flat:
                raise ValueError(
                    f"{type(optimizer).__module__}.{type(optimizer).__name__} would take a "
                    f"Euclidean step on parameter {i} of param group {gi}, a hypergeo "
                    f"ManifoldParameter on {p.manifold!r} of shape {tuple(p.shape)}: geoopt "
                    "reads manifolds only from its own ManifoldParameter. Use "
                    "hypergeo.optim.RiemannianAdam / RiemannianSGD (update='retr' is geoopt's "
                    "step), or give geoopt a geoopt.ManifoldParameter on geoopt.PoincareBall"
                )


_HOOK = register_optimizer_step_pre_hook(refuse_geoopt_step)
