r"""Value checks of hypergeo's public entry points, and the one switch that turns them off.

Every public function and layer that takes points checks that they are finite and lie on
the manifold (on the Poincaré ball of curvature ``-c``: ``sqrt(c)|x| <= 1`` up to rounding)
and raises ``ValueError`` naming the argument otherwise; tangent vectors and weights are
checked to be finite. The checks cost one reduction over the data (the norms every ball
operation computes anyway) and one host synchronisation per argument. Shape and dtype
checks are structural and always run.

The switch follows ``torch.distributions.Distribution.set_default_validate_args``:
:func:`set_default_validate_args` turns the value checks off (or on again) for the whole
process. Inside code compiled by ``torch.compile`` the value checks are skipped (they would need the
host to read the data). Internal calls between hypergeo functions skip re-validation: a
layer checks its inputs once and runs its inner steps under :func:`trusted`.
"""

from __future__ import annotations

import contextlib
import functools
import math
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, TypeVar

import torch
from torch import Tensor

__all__ = ["get_default_validate_args", "set_default_validate_args", "trusted"]

F = TypeVar("F", bound=Callable[..., Any])

_enabled = True
_local = threading.local()


def set_default_validate_args(value: bool) -> None:
    """Turn hypergeo's value checks (finite, on the manifold) on or off for the process.

    The name and meaning of ``torch.distributions.Distribution.set_default_validate_args``.
    Default ``True``. With ``False``, points off the manifold are no longer detected: the
    ball's operations then return finite but meaningless numbers for them.
    """
    global _enabled
    if not isinstance(value, bool):
        raise ValueError(f"value must be True or False, got {value!r}")
    _enabled = value


def get_default_validate_args() -> bool:
    """Whether hypergeo's value checks are on (see :func:`set_default_validate_args`)."""
    return _enabled


def _compiling() -> bool:
    compiler = getattr(torch, "compiler", None)
    return compiler is not None and compiler.is_compiling()


def eager() -> bool:
    """``False`` while ``torch.compile`` / ``torch.export`` trace: checks and choices that
    read tensor values on the host (index ranges, a kernel's fast-path test) are skipped
    there, so compiled graphs have no data-dependent branch and no host synchronisation."""
    return not _compiling()


_DISABLED: dict[Callable[..., Any], Callable[..., Any]] = {}


def eager_only(fn: F) -> F:
    """Run ``fn`` outside any ``torch.compile`` trace: called from compiled code it costs one
    graph break and runs eagerly (``torch.compiler.disable``, applied on first use so that
    importing hypergeo does not import dynamo). For the kNN searches, whose certified
    search branches on values."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        if _compiling():
            disabled = _DISABLED.get(fn)
            if disabled is None:
                disabled = _DISABLED[fn] = torch.compiler.disable(fn)
            return disabled(*args, **kwargs)
        return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


def active() -> bool:
    """Whether value checks run here: switched on, not inside :func:`trusted`, not compiling."""
    return _enabled and not getattr(_local, "depth", 0) and not _compiling()


@contextmanager
def _trusted() -> Iterator[None]:
    _local.depth = getattr(_local, "depth", 0) + 1
    try:
        yield
    finally:
        _local.depth -= 1


def trusted() -> contextlib.AbstractContextManager[None]:
    """Skip value checks of nested hypergeo calls (their inputs were checked by the caller).

    While compiling (no value checks run) it is ``contextlib.nullcontext()``, which dynamo
    traces through, so a graph break inside it does not split the layers around it.
    """
    return contextlib.nullcontext() if _compiling() else _trusted()


def _shape(t: Tensor) -> tuple[int, ...]:
    return tuple(t.shape)


def _raise_non_finite(t: Tensor, name: str, what: str) -> None:
    bad = int((~torch.isfinite(t)).sum())
    raise ValueError(
        f"{name} must contain only finite values ({what}), got {bad} NaN or infinite "
        f"entries in a tensor of shape {_shape(t)}"
    )


def check_finite(t: Tensor, name: str, what: str = "a tensor", force: bool = False) -> None:
    """Raise ``ValueError`` naming ``name`` if ``t`` holds NaN or +-inf (one read pass).

    Skipped when value checks are off (:func:`active`) unless ``force``.
    """
    if not (force or active()) or t.numel() == 0:
        return
    # aminmax propagates NaN and sees +-inf: one read pass, no boolean temporary
    if not t.is_floating_point():
        return
    if not bool(torch.isfinite(torch.stack(torch.aminmax(t.detach()))).all()):
        _raise_non_finite(t, name, what)


def check_weights(w: Tensor, name: str = "weights") -> None:
    """Raise ``ValueError`` unless ``w`` is finite and non-negative (one read pass)."""
    if not active() or w.numel() == 0:
        return
    lo, hi = (float(v) for v in torch.aminmax(w.detach().to(torch.float32)))
    if not (math.isfinite(lo) and math.isfinite(hi)):
        _raise_non_finite(w, name, "non-negative weights")
    if lo < 0:
        raise ValueError(
            f"{name} must be non-negative, got a minimum of {lo:.6g} in a tensor of shape "
            f"{_shape(w)}"
        )


def radius_tolerance(dtype: torch.dtype, dim: int) -> float:
    """How far past the boundary ``sqrt(c)|x|`` may be and still count as on it.

    ``(D + 8) eps`` of the dtype the norm is computed in (float32 for half precision) plus
    ``4 eps`` of the input dtype: the rounding of a point put on the boundary by a
    normalisation in that dtype and of its norm (Higham's bound for a ``D``-term sum). Inside
    a float32 island of autocast (:mod:`hypergeo.manifolds.precision`) the input dtype is
    the half-precision dtype the points were upcast from.
    """
    work = torch.float32 if torch.finfo(dtype).bits < 32 else dtype
    rounded = getattr(_local, "upcast_from", None)
    eps_in = max(torch.finfo(dtype).eps, torch.finfo(rounded).eps if rounded else 0.0)
    return (dim + 8) * torch.finfo(work).eps + 4 * eps_in


@contextmanager
def upcast_from(dtype: torch.dtype | None) -> Iterator[None]:
    """Within: points were upcast from ``dtype`` (their rounding sets the tolerance)."""
    previous = getattr(_local, "upcast_from", None)
    _local.upcast_from = dtype if previous is None else previous
    try:
        yield
    finally:
        _local.upcast_from = previous


def check_ball(
    x: Tensor, sqrt_c: Tensor | float, name: str, hint: str = "", force: bool = False
) -> None:
    """Raise ``ValueError`` unless every row of ``x: (..., D)`` is finite and in the closed ball.

    ``sqrt_c``: a float or a tensor broadcastable to ``(..., 1)``. The limit is
    ``1 + radius_tolerance(dtype, D)``: boundary points (``project``'s output, rounding)
    stay valid. Skipped when value checks are off (:func:`active`) unless ``force``.
    """
    if not (force or active()) or x.numel() == 0:
        return
    work = torch.float32 if torch.finfo(x.dtype).bits < 32 else None
    n = torch.linalg.vector_norm(x.detach(), dim=-1, keepdim=True, dtype=work)
    if isinstance(sqrt_c, Tensor):
        n = n * sqrt_c.detach().to(n.dtype)
        worst = float(n.amax())
    else:
        worst = float(n.amax()) * float(sqrt_c)
    limit = 1.0 + radius_tolerance(x.dtype, x.shape[-1])
    if worst <= limit:
        return
    if not bool(torch.isfinite(x).all()):
        _raise_non_finite(x, name, "points of the Poincaré ball")
    if math.isnan(worst):  # a finite x whose radius is NaN: only a NaN curvature does that
        raise ValueError(f"the curvature must be finite to check {name}")
    raise ValueError(
        f"{name} must lie on the Poincaré ball sqrt(c)|x| <= 1, got sqrt(c)|x| up to "
        f"{worst:.6g} (limit {limit:.8g}) in a tensor of shape {_shape(x)}"
        + (hint or "; map Euclidean features onto the ball with manifold.expmap0(v)")
    )
