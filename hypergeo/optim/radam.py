"""Riemannian Adam (Bécigneul & Ganea, ICLR 2019) on hypergeo manifolds."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from typing import Any

import torch
from torch import Tensor
from torch.optim.adam import adam as _torch_adam

from ..manifolds import validation as V
from ..manifolds.moments import adam_denominator
from ._common import (
    SMALL_NUMEL,
    RiemannianOptimizer,
    manifold_ops,
    sparse_rows,
    step_tensor,
)
from ._generic import ManifoldOps

__all__ = ["RiemannianAdam"]


class RiemannianAdam(RiemannianOptimizer):
    r"""Adam with Riemannian gradients on manifold parameters and ``torch.optim.Adam`` elsewhere.

    For a parameter ``x`` on a curved manifold (rows of shape ``(..., D)``, the ball of
    curvature ``-c``), with the Euclidean gradient ``g`` (negated if ``maximize``, plus
    ``weight_decay * x``, an L2 term on the coordinates):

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
    ``RiemannianAdam``.

    How each tensor is stepped:

    * plain tensors, learnable curvatures and :class:`~hypergeo.Euclidean` parameters:
      ``torch.optim.adam.adam``, torch's own implementation (``foreach=`` chooses it);
    * :class:`~hypergeo.PoincareBall` and :class:`~hypergeo.Lorentz` parameters: a fused
      per-row kernel (Riemannian gradient, moments, exponential map, projection and
      transport in a few passes), small tensors of one manifold concatenated into one call;
    * geoopt ``ManifoldParameter`` / ``ManifoldTensor`` (or any tensor with a geoopt-style
      ``.manifold``): that manifold's own ``egrad2rgrad``, ``component_inner``,
      ``retr_transp`` / ``expmap_transp``, so the step equals geoopt's (``update="retr"``);
      a manifold without these methods is refused when the optimiser is built;
    * sparse (COO) gradients, as ``nn.Embedding(sparse=True)`` gives: only the touched rows
      (points) are read and written, their moments updated lazily as
      ``torch.optim.SparseAdam`` does (bias corrections from the tensor's step count).

    Args:
        params: parameters or parameter groups.
        lr: learning rate. Default ``1e-3``.
        betas: coefficients of the running averages. Default ``(0.9, 0.999)``.
        eps: added to the denominator. Default ``1e-8``.
        weight_decay: L2 penalty added to the Euclidean gradient. Default ``0``.
        amsgrad: use the AMSGrad maximum of the second moments. Default ``False``.
        update: ``"expmap"`` (exponential map) or ``"retr"`` (retraction, geoopt's
            choice). Default ``"expmap"``.
        stabilize: every ``stabilize`` steps project the group's manifold parameters back
            onto their manifold and their moments onto the tangent spaces (geoopt's
            meaning). Default ``None`` (never).
        foreach: as ``torch.optim.Adam`` for the Euclidean tensors (``None``: torch's
            choice); for ball tensors ``False`` steps each tensor alone instead of batching
            the small ones. Default ``None``.
        maximize: maximise the objective. Default ``False``.
        capturable, differentiable, fused: torch's flags; only their defaults are supported
            (a ``ValueError`` otherwise).

    Example:
        >>> import torch, hypergeo
        >>> ball = hypergeo.PoincareBall()
        >>> lin = hypergeo.nn.MobiusLinear(3, 2, ball)  # weight: plain, bias: on the ball
        >>> opt = hypergeo.optim.RiemannianAdam(lin.parameters(), lr=0.1)
        >>> x = ball.expmap0(torch.randn(16, 3))
        >>> for _ in range(3):
        ...     opt.zero_grad()
        ...     ball.dist0(lin(x)).square().mean().backward()
        ...     opt.step()
        >>> bool(ball.check_point(lin.bias) is lin.bias)  # the bias stayed on the ball
        True
    """

    _tangent_state = ("exp_avg",)
    _needs_inner = True

    def __init__(
        self,
        params: Iterable[Tensor] | Iterable[dict[str, Any]],
        lr: float = 1e-3,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
        weight_decay: float = 0.0,
        amsgrad: bool = False,
        update: str = "expmap",
        *,
        stabilize: int | None = None,
        foreach: bool | None = None,
        maximize: bool = False,
        capturable: bool = False,
        differentiable: bool = False,
        fused: bool | None = None,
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
        defaults = dict(
            lr=lr,
            betas=tuple(betas),
            eps=eps,
            weight_decay=weight_decay,
            amsgrad=amsgrad,
            update=update,
            stabilize=stabilize,
            foreach=foreach,
            maximize=maximize,
            capturable=capturable,
            differentiable=differentiable,
            fused=fused,
        )
        super().__init__(params, defaults)

    def __setstate__(self, state: dict[str, Any]) -> None:
        super().__setstate__(state)
        for group in self.param_groups:
            group.setdefault("amsgrad", False)

    # ---------------------------------------------------------------------------------------

    def _state(self, p: Tensor, kind: str, amsgrad: bool) -> dict[str, Any]:
        """The state of ``p``, created as torch does (and one second moment per point)."""
        state = self.state[p]
        if "step" not in state:
            state["step"] = step_tensor()
            state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
            if kind == "fused":  # one second moment per point
                state["exp_avg_sq"] = p.new_zeros((*p.shape[:-1], 1))
            else:  # torch's layout (geoopt's too: component_inner broadcasts into it)
                state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
        elif kind == "fused" and state["exp_avg_sq"].shape[-1:] != (1,):
            # a state of the generic layout (a hyperboloid parameter's, saved before its step
            # was fused): its columns are equal, keep one
            for key in ("exp_avg_sq", "max_exp_avg_sq"):
                if key in state:
                    state[key] = state[key][..., :1].contiguous()
        if amsgrad and "max_exp_avg_sq" not in state:
            state["max_exp_avg_sq"] = torch.zeros_like(state["exp_avg_sq"])
        return state

    def _step_group(self, group: dict[str, Any]) -> bool:
        parts = self._partition(group)
        stepped: list[Tensor] = []
        # the manifold parameters first: a learnable curvature among the Euclidean ones moves
        # after them, and step() carries them to it (_follow_curvatures)
        if parts.fused:
            self._step_fused(group, parts.fused)
            stepped += parts.fused
        for p, ops in parts.generic:
            self._step_generic(group, p, ops)
            stepped.append(p)
        for p, kind, man in parts.sparse:
            self._step_sparse(group, p, kind, man)
            stepped.append(p)
        if parts.euclidean:
            self._step_euclidean(group, parts.euclidean)
            stepped += parts.euclidean
        k = group["stabilize"]
        return k is not None and any(int(self.state[p]["step"]) % k == 0 for p in stepped)

    def _step_euclidean(self, group: dict[str, Any], params: list[Tensor]) -> None:
        amsgrad = group["amsgrad"]
        grads, exp_avgs, exp_avg_sqs, max_sqs, steps = [], [], [], [], []
        for p in params:
            state = self._state(p, "euclidean", amsgrad)
            grads.append(p.grad)
            exp_avgs.append(state["exp_avg"])
            exp_avg_sqs.append(state["exp_avg_sq"])
            if amsgrad:
                max_sqs.append(state["max_exp_avg_sq"])
            steps.append(state["step"])
        beta1, beta2 = group["betas"]
        # torch >= 2.2 views complex tensors as real pairs when told (as its _init_group does)
        extra = {"has_complex": True} if any(p.is_complex() for p in params) else {}
        _torch_adam(
            params,
            grads,
            exp_avgs,
            exp_avg_sqs,
            max_sqs,
            steps,
            foreach=group["foreach"],
            amsgrad=amsgrad,
            beta1=beta1,
            beta2=beta2,
            lr=group["lr"],
            weight_decay=group["weight_decay"],
            eps=group["eps"],
            maximize=group["maximize"],
            **extra,
        )

    def _kernel_options(self, group: dict[str, Any], step: float) -> dict[str, Any]:
        beta1, beta2 = group["betas"]
        return dict(
            lr=float(group["lr"]),
            beta1=beta1,
            beta2=beta2,
            eps=group["eps"],
            bias_correction1=1 - beta1**step,
            bias_correction2=1 - beta2**step,
            weight_decay=group["weight_decay"],
            maximize=group["maximize"],
            retraction=group["update"] == "retr",
        )

    def _step_fused(self, group: dict[str, Any], params: list[Tensor]) -> None:
        amsgrad = group["amsgrad"]
        batches: dict[tuple[Any, ...], list[tuple[Tensor, dict[str, Any]]]] = {}
        for p in params:
            state = self._state(p, "fused", amsgrad)
            state["step"] += 1
            step = float(state["step"])
            ckey = p.manifold.row_step().key
            if group["foreach"] is False or p.numel() > SMALL_NUMEL:
                key: tuple[Any, ...] = (id(p),)
            else:
                key = (p.dtype, p.device, p.shape[-1], ckey, step)
            batches.setdefault(key, []).append((p, state))
        for batch in batches.values():
            p0, state0 = batch[0]
            D = p0.shape[-1]
            rs = p0.manifold.row_step()
            c = rs.c
            opts = self._kernel_options(group, float(state0["step"]))
            if len(batch) == 1:
                with self._naming_errors(group, [(p0, p0, p0.grad)]), _undo_steps(batches):
                    rs.adam_rows(
                        p0.view(-1, D),
                        p0.grad.reshape(-1, D).contiguous(),
                        state0["exp_avg"].view(-1, D),
                        state0["exp_avg_sq"].view(-1, 1),
                        state0["max_exp_avg_sq"].view(-1, 1) if amsgrad else None,
                        c,
                        **opts,
                    )
                batch.clear()
                continue
            ps = [p for p, _ in batch]
            sts = [s for _, s in batch]
            rows = [p.numel() // D for p in ps]
            x = torch.cat([p.view(-1, D) for p in ps])
            m = torch.cat([s["exp_avg"].view(-1, D) for s in sts])
            v = torch.cat([s["exp_avg_sq"].view(-1, 1) for s in sts])
            vmax = torch.cat([s["max_exp_avg_sq"].view(-1, 1) for s in sts]) if amsgrad else None
            g = torch.cat([p.grad.reshape(-1, D) for p in ps])
            with self._naming_errors(group, [(p, p, p.grad) for p in ps]), _undo_steps(batches):
                rs.adam_rows(x, g, m, v, vmax, c, **opts)
            batch.clear()
            _copy_back([p.view(-1, D) for p in ps], x.split(rows))
            _copy_back([s["exp_avg"].view(-1, D) for s in sts], m.split(rows))
            _copy_back([s["exp_avg_sq"].view(-1, 1) for s in sts], v.split(rows))
            if vmax is not None:
                _copy_back([s["max_exp_avg_sq"].view(-1, 1) for s in sts], vmax.split(rows))

    def _adam_generic(
        self,
        group: dict[str, Any],
        x: Tensor,
        grad: Tensor,
        state: dict[str, Any],
        ops: ManifoldOps,
        exp_avg: Tensor,
        exp_avg_sq: Tensor,
        max_sq: Tensor | None,
    ) -> tuple[Tensor, Tensor, Tensor, Tensor | None]:
        """The Riemannian Adam step through ``ops``; returns ``x', m', v, vmax``."""
        beta1, beta2 = group["betas"]
        lr, eps, wd = group["lr"], group["eps"], group["weight_decay"]
        if group["maximize"]:
            grad = -grad
        if wd != 0:
            grad = grad.add(x, alpha=wd)
        rgrad = ops.egrad2rgrad(x, grad)
        sq = ops.sqnorm(x, rgrad)
        step = float(state["step"])
        bias_correction1 = 1 - beta1**step
        bias_correction2 = 1 - beta2**step
        exp_avg.mul_(beta1).add_(rgrad, alpha=1 - beta1)
        denom = adam_denominator(
            exp_avg_sq, max_sq, sq, beta2=beta2, eps=eps, bias_correction2=bias_correction2
        )
        direction = exp_avg.div(bias_correction1) / denom
        new_x, new_m = ops.move(x, -lr * direction, exp_avg, group["update"])
        assert new_m is not None
        return new_x, new_m, exp_avg_sq, max_sq

    def _step_generic(self, group: dict[str, Any], p: Tensor, ops: ManifoldOps) -> None:
        self._check_step(group, p, p, p.grad, ops)
        state = self._state(p, "generic", group["amsgrad"])
        state["step"] += 1
        with V.trusted():
            new_x, new_m, _, _ = self._adam_generic(
                group,
                p,
                p.grad,
                state,
                ops,
                state["exp_avg"],
                state["exp_avg_sq"],
                state.get("max_exp_avg_sq"),
            )
        p.copy_(new_x)
        state["exp_avg"].copy_(new_m)

    def _step_sparse(self, group: dict[str, Any], p: Tensor, kind: str, man: Any) -> None:
        """Touched rows only: gather, step as dense rows, scatter back (lazy moments)."""
        idx, gv = sparse_rows(p, p.grad, kind)
        amsgrad = group["amsgrad"]
        state = self._state(p, kind, amsgrad)
        state["step"] += 1
        x = p[idx]
        m = state["exp_avg"][idx]
        v = state["exp_avg_sq"][idx]
        vmax = state["max_exp_avg_sq"][idx] if amsgrad else None
        if kind == "fused":
            D = p.shape[-1]
            rs = man.row_step()
            with self._naming_errors(group, [(p, x, gv)]):
                rs.adam_rows(
                    x.view(-1, D),
                    gv.reshape(-1, D).contiguous(),
                    m.view(-1, D),
                    v.view(-1, 1),
                    None if vmax is None else vmax.view(-1, 1),
                    rs.c,
                    **self._kernel_options(group, float(state["step"])),
                )
        elif kind == "euclidean":
            x, m, v, vmax = _adam_rows_euclidean(group, x, gv, m, v, vmax, float(state["step"]))
        else:
            ops = manifold_ops(kind, man)
            self._check_step(group, p, x, gv, ops)
            with V.trusted():
                x, m, v, vmax = self._adam_generic(
                    group,
                    x,
                    gv,
                    state,
                    ops,
                    m,
                    v,
                    vmax,  # type: ignore[arg-type]
                )
        p[idx] = x
        state["exp_avg"][idx] = m
        state["exp_avg_sq"][idx] = v
        if vmax is not None:
            state["max_exp_avg_sq"][idx] = vmax


def _adam_rows_euclidean(
    group: dict[str, Any],
    x: Tensor,
    g: Tensor,
    m: Tensor,
    v: Tensor,
    vmax: Tensor | None,
    step: float,
) -> tuple[Tensor, Tensor, Tensor, Tensor | None]:
    """Adam (torch's formula) on gathered rows: the lazy update of ``torch.optim.SparseAdam``."""
    beta1, beta2 = group["betas"]
    if group["maximize"]:
        g = -g
    if group["weight_decay"] != 0:
        g = g.add(x, alpha=group["weight_decay"])
    m.lerp_(g, 1 - beta1)
    v.mul_(beta2).addcmul_(g, g, value=1 - beta2)
    second = v
    if vmax is not None:
        torch.maximum(vmax, v, out=vmax)
        second = vmax
    bias_correction1 = 1 - beta1**step
    bias_correction2 = 1 - beta2**step
    denom = (second.sqrt() / bias_correction2**0.5).add_(group["eps"])
    x = x.addcdiv(m, denom, value=-group["lr"] / bias_correction1)
    return x, m, v, vmax


@contextmanager
def _undo_steps(batches: dict[Any, list[tuple[Tensor, dict[str, Any]]]]) -> Iterator[None]:
    """On an error, take back the step count of every parameter not stepped yet (the batches
    not cleared), as the generic path, which counts a step only after its checks."""
    try:
        yield
    except ValueError:
        for batch in batches.values():
            for _, state in batch:
                state["step"] -= 1
        raise


def _copy_back(dst: list[Tensor], src: Iterable[Tensor]) -> None:
    """``d.copy_(s)`` for each pair, as one multi-tensor op where torch has it."""
    src = list(src)
    if hasattr(torch, "_foreach_copy_"):
        torch._foreach_copy_(dst, src)
    else:  # pragma: no cover - torch < 2.1
        for d, s in zip(dst, src, strict=True):
            d.copy_(s)
