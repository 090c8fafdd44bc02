"""``check_layer``: a layer maps points to points, finitely, and keeps the symmetries it claims."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import torch
from torch import Tensor, nn

from .check import CheckError
from .isometries import Isometry, as_isometry
from .models import ModelSpec, model_for
from .tolerance import Tolerance, tolerance

__all__ = ["LayerFailure", "LayerReport", "check_layer"]

_F64 = torch.float64


@dataclass
class LayerFailure:
    """One failed property of a layer, on the smallest input found (fewest batch entries, points).

    Attributes:
        check: which property; reasons: what failed; input_shape, input: the input.
    """

    check: str
    reasons: list[str]
    input_shape: tuple[int, ...]
    input: Tensor

    def __str__(self) -> str:
        lines = [f"{self.check}: fails on an input of shape {self.input_shape}"]
        lines += [f"  {r}" for r in self.reasons]
        if self.input.numel() <= 48:
            lines.append(f"  input = {self.input.tolist()}")
        return "\n".join(lines)


@dataclass
class LayerReport:
    """What :func:`check_layer` ran and what failed; truthy if everything held."""

    layer: str
    dtype: torch.dtype
    checks: list[str]
    equivariance: tuple[str, ...]
    failures: list[LayerFailure] = field(default_factory=list)
    unused_parameters: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return not self.failures

    def __bool__(self) -> bool:
        return self.passed

    def __str__(self) -> str:
        eq = ", ".join(self.equivariance) if self.equivariance else "none claimed"
        head = f"check_layer({self.layer}), {self.dtype}, equivariance: {eq}"
        if self.passed:
            return f"{head}: all {len(self.checks)} checks hold"
        return f"{head}: {len(self.failures)} failed\n\n" + "\n\n".join(
            str(f) for f in self.failures
        )


def _claimed_kinds(layer: nn.Module, equivariance: object, kinds: list[str]) -> tuple[str, ...]:
    claim = getattr(layer, "equivariance", None) if equivariance is None else equivariance
    if claim is None or claim is False:
        return ()
    if claim is True or claim == "all":
        return tuple(dict.fromkeys(kinds))
    if isinstance(claim, str):
        claim = (claim,)
    claim = tuple(claim)
    if not all(isinstance(c, str) for c in claim):
        raise ValueError(f"equivariance must be True, 'all' or isometry kinds, got {claim!r}")
    return claim


def _infer_dim(layer: nn.Module, dim: int | None) -> int:
    if dim is not None:
        return int(dim)
    for attr in ("in_features", "in_dim", "in_channels"):
        value = getattr(layer, attr, None)
        if isinstance(value, int):
            return value
    raise ValueError(
        f"dim must be given: {type(layer).__name__} has no in_features / in_dim / in_channels"
    )


def _draw_points(
    spec: ModelSpec,
    manifold: object,
    shape: tuple[int, ...],
    dim: int,
    dtype: torch.dtype,
    gen: torch.Generator,
    regime_idx: tuple[int, ...],
) -> Tensor:
    m = 1
    for s in shape:
        m *= s
    A = spec.ambient_dim(dim)
    allowed = torch.tensor(regime_idx)
    reg = allowed[torch.randint(len(allowed), (m,), generator=gen)]
    t = torch.rand(m, generator=gen, dtype=_F64)
    d = 2 * torch.rand(m, A, generator=gen, dtype=_F64) - 1
    return spec.points(manifold, reg, t, d, dtype).reshape(*shape, A)


def check_layer(
    layer: nn.Module,
    manifold: object,
    *,
    manifold_out: object | None = None,
    dim: int | None = None,
    points: int = 12,
    batch: Sequence[int] = (2,),
    dtype: torch.dtype = torch.float64,
    device: torch.device | str | None = None,
    seed: int = 0,
    examples: int = 3,
    call: Callable[[nn.Module, Tensor], Tensor] | None = None,
    equivariance: bool | str | Sequence[str] | None = None,
    isometries: Sequence[Isometry | Callable[[Tensor], Tensor]] | None = None,
    model: ModelSpec | None = None,
    model_out: ModelSpec | None = None,
    regimes: Sequence[str] | None = None,
    tol: Tolerance | None = None,
    min_points: int | None = None,
    extremes: bool = True,
    raise_on_failure: bool = True,
) -> LayerReport:
    """Check a layer on points of ``manifold``: points out, finite forward/backward, equivariance.

    The input is ``x: (*batch, points, A)`` drawn from every regime of the model (``A = dim``
    on the ball, ``dim + 1`` on the hyperboloid), ``examples`` draws, one set of coincident
    points and (``extremes``) one set cycling through the model's extreme points (the origin,
    the boundary / far out). Checks, each reported with the smallest failing input found (batch
    and point count shrunk):

    - ``points to points``: the output is finite and lies on ``manifold_out``;
    - ``finite backward``: the gradients of a random linear functional of the output with
      respect to the input and every parameter are finite (parameters that get no gradient
      are listed in ``report.unused_parameters``, not failed);
    - ``equivariance`` (only where claimed, by ``equivariance=`` or a ``layer.equivariance``
      attribute: ``True``/``"all"`` or isometry kinds such as ``"orthogonal"``,
      ``"translation"``, ``"boost"``): ``layer(g x) = g layer(x)`` for each isometry ``g`` of
      those kinds, applied to input and output alike.

    Args:
        layer: the module (``layer(x)``, or ``call(layer, x)``).
        manifold, manifold_out: the input and output manifolds (default: the same).
        dim: the input manifold dimension (default: ``layer.in_features`` / ``in_dim``).
        points, batch: the input's point count and leading shape.
        dtype, device: of the input; the layer is moved to them.
        seed: seed of the draws; ``examples``: how many random inputs.
        call: how to apply the layer (default ``layer(x)``).
        equivariance: the claim to check (overrides ``layer.equivariance``).
        isometries: use these instead of the model's random ones.
        model, model_out: model specs (default: registered for the manifolds).
        regimes: point regimes of the inputs (default all).
        tol: tolerance (default :func:`tolerance` of ``dtype``).
        min_points: smallest point count to shrink to (default ``layer.k`` or 1).
        extremes: also feed the model's extreme points.
        raise_on_failure: raise :class:`CheckError` if a check fails.

    Example:
        >>> import torch, hypergeo
        >>> from hypergeo.testing import check_layer
        >>> ball = hypergeo.PoincareBall(c=1.0)
        >>> layer = hypergeo.nn.DHGC(3, 4, k=3, manifold=ball)
        >>> check_layer(layer, ball).passed
        True
    """
    manifold_out = manifold if manifold_out is None else manifold_out
    spec = model if model is not None else model_for(manifold)
    spec_out = model_out if model_out is not None else model_for(manifold_out)
    tol = tolerance(dtype) if tol is None else tol
    dim = _infer_dim(layer, dim)
    batch = tuple(int(b) for b in batch)
    if points < 1 or any(b < 1 for b in batch):
        raise ValueError(f"points and batch sizes must be >= 1, got {points}, {batch}")
    if min_points is None:
        k = getattr(layer, "k", None)
        min_points = k if isinstance(k, int) and k >= 1 else 1
    regime_idx = (
        tuple(range(len(spec.regimes)))
        if regimes is None
        else tuple(spec.regimes.index(r) for r in regimes)
    )
    apply = call if call is not None else (lambda mod, inp: mod(inp))
    layer = layer.to(dtype=dtype, device=device)
    gen = torch.Generator().manual_seed(seed)
    if isometries is None:
        isos = spec.isometries(manifold, dim, gen)
    else:
        isos = [as_isometry(g) for g in isometries]
    claimed = _claimed_kinds(layer, equivariance, [g.kind for g in isos])
    checked = [g for g in isos if g.kind in claimed]
    unknown = [c for c in claimed if c not in {g.kind for g in isos}]
    shape = (*batch, points)
    inputs = [
        _draw_points(spec, manifold, shape, dim, dtype, gen, regime_idx) for _ in range(examples)
    ]
    one = _draw_points(spec, manifold, (1,), dim, dtype, gen, regime_idx)
    inputs.append(one.expand(*shape, one.shape[-1]).contiguous())
    if extremes:
        ext = torch.stack(list(spec.extremes(manifold, dim, dtype).values()))
        cyc = ext[torch.arange(points) % ext.shape[0]]
        inputs.append(cyc.expand(*shape, cyc.shape[-1]).contiguous())
    inputs = [x.to(device) if device is not None else x for x in inputs]

    checks = ["points to points", "finite backward"] + [
        f"equivariance under {g!r}" for g in checked
    ]
    report = LayerReport(repr(layer), dtype, checks, claimed)
    if unknown:
        report.failures.append(
            LayerFailure(
                "equivariance",
                [
                    f"claimed kinds {unknown} have no isometries here (available: "
                    f"{sorted({g.kind for g in isos})})"
                ],
                (),
                torch.empty(0),
            )
        )
    unused: set[str] = set()

    def forward_check(x: Tensor) -> list[str]:
        out = apply(layer, x)
        if not isinstance(out, Tensor):
            return [f"the output is a {type(out).__name__}, not a tensor of points"]
        reasons = []
        flat = out.detach().reshape(-1, out.shape[-1])
        if not bool(torch.isfinite(flat).all()):
            reasons.append(f"{int((~torch.isfinite(flat)).sum())} output values are not finite")
        res = spec_out.residual(manifold_out, flat)
        bad = ~(res <= tol.atol + tol.rtol)
        if bool(bad.any()):
            reasons.append(
                f"{int(bad.sum())} of {flat.shape[0]} output points are off the output manifold "
                f"(largest relative residual {float(res.nan_to_num(nan=float('inf')).max()):.3g})"
            )
        return reasons

    def backward_check(x: Tensor) -> list[str]:
        xi = x.detach().clone().requires_grad_(True)
        params = [(n, p) for n, p in layer.named_parameters() if p.requires_grad]
        out = apply(layer, xi)
        w = torch.linspace(0.5, 1.5, out.numel(), dtype=out.dtype, device=out.device)
        grads = torch.autograd.grad(
            (out * w.reshape(out.shape)).sum(), [xi] + [p for _, p in params], allow_unused=True
        )
        reasons = []
        for (name, _), g in zip([("input x", None), *params], grads, strict=True):
            if g is None:
                if name != "input x":
                    unused.add(name)
                continue
            if not bool(torch.isfinite(g).all()):
                reasons.append(
                    f"the gradient of {name} has {int((~torch.isfinite(g)).sum())} "
                    "non-finite values"
                )
        return reasons

    def equivariance_check(g: Isometry) -> Callable[[Tensor], list[str]]:
        def run(x: Tensor) -> list[str]:
            with torch.no_grad():
                lhs = apply(layer, g(x))
                rhs = g(apply(layer, x))
            a = lhs.detach().to(_F64).reshape(-1, lhs.shape[-1])
            e = rhs.detach().to(_F64).reshape(-1, rhs.shape[-1])
            kap = torch.maximum(
                spec_out.conditioning(manifold_out, a), spec_out.conditioning(manifold_out, e)
            )
            kin = spec.conditioning(manifold, g(x).reshape(-1, x.shape[-1])).max()
            kap = torch.maximum(kap, kin)
            err = (a - e).abs().amax(-1)
            allowed = tol.allowed(spec_out.scale(manifold_out), e.abs().amax(-1), kap)
            bad = ~(err <= allowed)
            if bool(bad.any()):
                i = int((err / allowed).nan_to_num(nan=float("inf")).argmax())
                return [
                    f"layer(g x) != g(layer(x)) at {int(bad.sum())} of {a.shape[0]} output "
                    f"points; worst error {float(err[i]):.3g} > allowed {float(allowed[i]):.3g}"
                ]
            return []

        return run

    def guarded(fn: Callable[[Tensor], list[str]]) -> Callable[[Tensor], list[str]]:
        def run(x: Tensor) -> list[str]:
            try:
                return fn(x)
            except Exception as exc:
                if isinstance(exc, KeyboardInterrupt):
                    raise
                return [f"raised {type(exc).__name__}: {exc}"]

        return run

    named = [
        ("points to points", guarded(forward_check)),
        ("finite backward", guarded(backward_check)),
    ]
    named += [(f"equivariance under {g!r}", guarded(equivariance_check(g))) for g in checked]
    for name, fn in named:
        for x in inputs:
            reasons = fn(x)
            if reasons:
                x_small, reasons = _shrink_input(fn, x, reasons, min_points)
                report.failures.append(LayerFailure(name, reasons, tuple(x_small.shape), x_small))
                break
    report.unused_parameters = sorted(unused)
    if raise_on_failure and not report.passed:
        raise CheckError(report)
    return report


def _shrink_input(
    fn: Callable[[Tensor], list[str]], x: Tensor, reasons: list[str], min_points: int
) -> tuple[Tensor, list[str]]:
    """Fewer batch entries, then fewer points, while the check still fails."""
    best, best_reasons = x, reasons
    # one batch entry: the first failing one
    if best.dim() > 2:
        flat = best.reshape(-1, *best.shape[-2:])
        for i in range(flat.shape[0]):
            cand = flat[i : i + 1].reshape(*([1] * (best.dim() - 2)), *best.shape[-2:])
            r = fn(cand)
            if r:
                best, best_reasons = cand, r
                break
    # fewer points: drop halves / single points from the end or the front
    changed = True
    while changed and best.shape[-2] > min_points:
        changed = False
        n = best.shape[-2]
        for keep in sorted({max(min_points, n // 2), n - 1}):
            for cand in (best[..., :keep, :], best[..., n - keep :, :]):
                r = fn(cand.contiguous())
                if r:
                    best, best_reasons, changed = cand.contiguous(), r, True
                    break
            if changed:
                break
    return best, best_reasons
