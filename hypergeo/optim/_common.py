"""Shared machinery of the Riemannian optimisers: parameter kinds, torch's optimiser
conventions, state-dict compatibility, ``stabilize`` and the sparse-row helpers."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import torch
from torch import Tensor

from ..manifolds import Manifold
from ._ball import is_ball
from ._generic import ManifoldOps, foreign_ops, hypergeo_ops, missing_methods, move
from .parameter import ManifoldParameter

__all__ = ["UPDATES", "RiemannianOptimizer", "check_update", "move", "param_kind"]

Update = Literal["expmap", "retr"]
UPDATES = ("expmap", "retr")

#: Ball tensors with at most this many entries are concatenated into one call of the fused
#: kernel (the per-tensor fixed cost dominates there); larger ones are stepped in place.
SMALL_NUMEL = 1 << 14

Kind = Literal["euclidean", "ball", "manifold", "foreign"]


def param_kind(p: Tensor) -> tuple[Kind, Any]:
    """How a parameter is stepped, and its manifold.

    ``"euclidean"``: plain tensors and parameters on a flat manifold (torch's Adam / SGD);
    ``"ball"``: hypergeo's :class:`~hypergeo.PoincareBall` (the fused per-row kernel);
    ``"manifold"``: any other curved hypergeo manifold (the generic path);
    ``"foreign"``: a tensor with a ``.manifold`` that is not a hypergeo manifold, such as a
    geoopt ``ManifoldParameter`` (the generic path through that manifold's own methods).
    """
    man = p.manifold if isinstance(p, ManifoldParameter) else getattr(p, "manifold", None)
    if man is None:
        return "euclidean", None
    if isinstance(man, Manifold):
        if man.is_flat:
            return "euclidean", None
        return ("ball" if is_ball(man) else "manifold"), man
    return "foreign", man


def manifold_ops(kind: Kind, manifold: Any) -> ManifoldOps:
    """The generic path's view of a ``"manifold"`` or ``"foreign"`` parameter's manifold."""
    return foreign_ops(manifold) if kind == "foreign" else hypergeo_ops(manifold)


def check_update(update: str) -> None:
    """Raise ``ValueError`` unless ``update`` names a supported update rule."""
    if update not in UPDATES:
        raise ValueError(f"update must be one of {UPDATES}, got {update!r}")


def check_torch_options(
    foreach: bool | None, differentiable: bool, capturable: bool, fused: bool | None
) -> None:
    """Accept torch's optimiser flags where hypergeo has their meaning; refuse the rest."""
    if foreach not in (None, True, False):
        raise ValueError(f"foreach must be None, True or False, got {foreach!r}")
    if differentiable:
        raise ValueError(
            "differentiable=True is not supported: the Riemannian steps run under no_grad "
            "(as torch's default); pass differentiable=False"
        )
    if capturable:
        raise ValueError(
            "capturable=True is not supported: the bias corrections are host-side numbers "
            "(as torch's default); pass capturable=False"
        )
    if fused:
        raise ValueError(
            "fused=True is not supported: Euclidean tensors use torch's for-loop or foreach "
            "implementation (foreach=), ball tensors hypergeo's fused per-row kernel; pass "
            "fused=None"
        )


def check_stabilize(stabilize: int | None) -> None:
    """``stabilize`` is ``None`` or a positive number of steps (geoopt's meaning)."""
    if stabilize is not None and (
        isinstance(stabilize, bool) or not isinstance(stabilize, int) or stabilize < 1
    ):
        raise ValueError(f"stabilize must be None or an int >= 1, got {stabilize!r}")


@dataclass
class Parts:
    """The parameters of one group that have gradients, sorted by how they are stepped."""

    euclidean: list[Tensor] = field(default_factory=list)
    ball: list[Tensor] = field(default_factory=list)
    generic: list[tuple[Tensor, ManifoldOps]] = field(default_factory=list)
    sparse: list[tuple[Tensor, Kind, Any]] = field(default_factory=list)


def step_tensor(value: float = 0.0) -> Tensor:
    """A step counter as torch keeps it (a 0-d float32 CPU tensor, for-loop / foreach)."""
    return torch.tensor(float(value), dtype=torch.float32)


def sparse_rows(p: Tensor, grad: Tensor, kind: Kind) -> tuple[tuple[Tensor, ...], Tensor]:
    """The touched index tuple and the gradient values of a sparse COO gradient.

    ``grad`` is coalesced (duplicate indices summed); for manifold parameters the manifold
    axis must be dense (``nn.Embedding(sparse=True)`` gives ``sparse_dim = 1``), so that
    whole points are gathered.
    """
    if grad.layout != torch.sparse_coo:
        raise ValueError(
            f"sparse gradients must be COO (as nn.Embedding(sparse=True) gives), got layout "
            f"{grad.layout} for a parameter of shape {tuple(p.shape)}"
        )
    grad = grad.coalesce()
    if kind != "euclidean" and grad.dense_dim() < 1:
        raise ValueError(
            "a sparse gradient of a manifold parameter must keep the manifold (last) axis "
            f"dense (sparse_dim < {p.dim()}), got sparse_dim={grad.sparse_dim()} for shape "
            f"{tuple(p.shape)}"
        )
    idx = tuple(grad.indices())
    return idx, grad.values()


class RiemannianOptimizer(torch.optim.Optimizer):
    """Base of the Riemannian optimisers: parameter sorting, torch's flags, ``stabilize``.

    Subclasses implement ``_step_group(group)``. Parameters are sorted each step by
    :func:`param_kind`; foreign manifold tensors that lack the methods a step needs are
    refused in ``add_param_group``, so a geoopt parameter never silently takes a Euclidean
    step.
    """

    #: Keys of ``param_groups`` added after the first release, with their defaults: filled
    #: in when an older state dict is loaded.
    _new_group_keys: ClassVar[dict[str, Any]] = {
        "foreach": None,
        "maximize": False,
        "differentiable": False,
        "capturable": False,
        "fused": None,
        "stabilize": None,
    }
    #: Per-parameter state tensors that are tangent vectors (projected by ``stabilize``).
    _tangent_state: tuple[str, ...] = ()
    #: Whether the step needs the manifold's squared norm (Adam's second moment).
    _needs_inner: bool = False

    def _transports(self, group: dict[str, Any]) -> bool:
        """Whether the step transports a state vector (Adam always; SGD with momentum)."""
        return True

    def __init__(
        self, params: Iterable[Tensor] | Iterable[dict[str, Any]], defaults: dict[str, Any]
    ) -> None:
        check_update(defaults["update"])
        check_stabilize(defaults["stabilize"])
        check_torch_options(
            defaults["foreach"],
            defaults["differentiable"],
            defaults["capturable"],
            defaults["fused"],
        )
        super().__init__(params, defaults)

    def add_param_group(self, param_group: dict[str, Any]) -> None:
        """Add a group (as ``torch.optim.Optimizer``), validating its options and tensors."""
        super().add_param_group(param_group)
        group = self.param_groups[-1]
        check_update(group["update"])
        check_stabilize(group["stabilize"])
        check_torch_options(
            group["foreach"], group["differentiable"], group["capturable"], group["fused"]
        )
        index = len(self.param_groups) - 1
        for i, p in enumerate(group["params"]):
            kind, man = param_kind(p)
            if kind != "foreign":
                continue
            missing = missing_methods(
                man,
                group["update"],
                transport=self._transports(group),
                inner=self._needs_inner,
                stabilize=group["stabilize"] is not None,
            )
            if missing:
                raise ValueError(
                    f"parameter {i} of param group {index} ({type(p).__name__}, shape "
                    f"{tuple(p.shape)}) has a manifold {type(man).__name__} without "
                    f"{', '.join(missing)}: {type(self).__name__} cannot make its Riemannian "
                    "step and will not make a Euclidean one"
                )

    def __setstate__(self, state: dict[str, Any]) -> None:
        # torch.optim.Optimizer.load_state_dict goes through here: fill the group keys that
        # state dicts of earlier hypergeo versions lack, and turn their integer step counts
        # into torch's 0-d tensors (the only layout change; all other tensors are as before).
        super().__setstate__(state)
        for group in self.param_groups:
            for key, default in self._new_group_keys.items():
                group.setdefault(key, default)
            group.setdefault("update", "expmap")
            for p in group["params"]:
                p_state = self.state.get(p)
                if p_state and "step" in p_state and not torch.is_tensor(p_state["step"]):
                    p_state["step"] = step_tensor(p_state["step"])

    @torch.no_grad()
    def step(self, closure: Callable[[], Tensor] | None = None) -> Tensor | None:
        """Perform one optimisation step; ``closure`` re-evaluates the loss (optional)."""
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            if self._step_group(group) and group["stabilize"] is not None:
                self.stabilize_group(group)
        return loss

    def _step_group(self, group: dict[str, Any]) -> bool:
        """Step one group; return whether ``stabilize`` is due (geoopt's rule)."""
        raise NotImplementedError

    @staticmethod
    def _partition(group: dict[str, Any]) -> Parts:
        parts = Parts()
        for p in group["params"]:
            grad = p.grad
            if grad is None:
                continue
            kind, man = param_kind(p)
            if grad.layout != torch.strided:
                parts.sparse.append((p, kind, man))
            elif kind == "euclidean":
                parts.euclidean.append(p)
            elif kind == "ball" and p.dim() >= 1 and p.is_contiguous():
                parts.ball.append(p)
            else:
                parts.generic.append((p, manifold_ops(kind, man)))
        return parts

    @torch.no_grad()
    def stabilize(self) -> None:
        """Project every manifold parameter (and its moments) back onto its manifold.

        geoopt's ``stabilize``: ``p <- projx(p)``, moments ``<- proju(p, .)``; run
        automatically every ``stabilize`` steps when the group's ``stabilize`` is set.
        """
        for group in self.param_groups:
            self.stabilize_group(group)

    @torch.no_grad()
    def stabilize_group(self, group: dict[str, Any]) -> None:
        """:meth:`stabilize` for one parameter group."""
        for p in group["params"]:
            kind, man = param_kind(p)
            if kind == "euclidean":
                continue
            ops = manifold_ops(kind, man)
            p.copy_(ops.projx(p))
            state = self.state.get(p)
            if not state:
                continue
            for key in self._tangent_state:
                if state.get(key) is not None:
                    state[key].copy_(ops.proju(p, state[key]))
