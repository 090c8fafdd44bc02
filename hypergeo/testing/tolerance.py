r"""Tolerances per dtype for the identity checkers, in units of the dtype's rounding error.

An identity ``lhs = rhs`` holds for a row when

.. math::
    \operatorname{err} \le \kappa \, (\mathrm{atol} \cdot R + \mathrm{rtol} \cdot |\mathrm{rhs}|)

with ``R`` the model's length unit (the radius ``1/sqrt(c)`` of the ball, ``1`` for flat
space), ``|rhs|`` the size of the expected value and ``kappa >= 1`` the conditioning of the
points involved, as the model reports it (``1 / (1 - c|x|^2)`` on the ball: the factor by
which one rounding step of a coordinate grows into a geodesic length near the boundary).
``rtol`` and ``atol`` are ``64 eps`` of the dtype: a correct implementation loses a few
rounding steps in a chain of maps, a wrong one is off by orders of magnitude more.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = [
    "BOUNDARY_DEPTH",
    "TOLERANCE_FACTOR",
    "Tolerance",
    "assert_close",
    "boundary_depth",
    "tolerance",
]

#: ``rtol = atol = factor * eps`` per dtype (see :func:`tolerance`); other dtypes get 64.
#: The half types get 8: 64 eps would be a relative tolerance of 6% (float16) or 50%.
TOLERANCE_FACTOR: dict[torch.dtype, float] = {
    torch.float64: 64.0,
    torch.float32: 64.0,
    torch.float16: 8.0,
    torch.bfloat16: 8.0,
}

#: Deepest boundary regime per dtype: points are drawn down to ``10**-depth`` of the radius
#: inside the ball (and as far out on the hyperboloid as the same conditioning allows).
BOUNDARY_DEPTH: dict[torch.dtype, float] = {
    torch.float64: 6.0,
    torch.float32: 2.5,
    torch.float16: 1.0,
    torch.bfloat16: 1.0,
}


@dataclass(frozen=True)
class Tolerance:
    """Relative and absolute tolerance of one dtype (the absolute one in units of ``R``).

    Args:
        rtol: relative tolerance, times the size of the expected value.
        atol: absolute tolerance, times the model's length unit ``R``.

    Both are multiplied by the conditioning ``kappa >= 1`` of the row's points before use.
    """

    rtol: float
    atol: float

    def allowed(
        self,
        scale: float | Tensor,
        size: Tensor,
        kappa: Tensor | float = 1.0,
        kappa_abs: Tensor | float | None = None,
    ) -> Tensor:
        """``kappa_abs * atol * scale + kappa * rtol * size`` per row (``kappa_abs = kappa``
        unless given)."""
        ka = kappa if kappa_abs is None else kappa_abs
        return ka * self.atol * scale + kappa * self.rtol * size

    def scaled(self, factor: float) -> Tolerance:
        """The same tolerance times ``factor`` (looser for ``factor > 1``)."""
        return Tolerance(self.rtol * factor, self.atol * factor)


def _check_dtype(dtype: torch.dtype) -> None:
    if not isinstance(dtype, torch.dtype) or not dtype.is_floating_point:
        raise ValueError(f"dtype must be a floating-point torch.dtype, got {dtype!r}")


def tolerance(dtype: torch.dtype) -> Tolerance:
    """The default :class:`Tolerance` of ``dtype``: ``rtol = atol = factor * eps``.

    ``factor`` is 64 in float64 and float32 (``1.4e-14`` and ``7.6e-6``) and 8 in float16 and
    bfloat16 (``7.8e-3`` and ``6.3e-2``), before the conditioning factor ``kappa``. The
    shipped Poincaré ball stays within 5 eps (times ``kappa``) on every identity over 49,152
    examples per dtype (``c`` from ``1e-6`` to ``100``, ``D`` from 1 to 16; see
    :func:`~hypergeo.testing.error_ratios` and ``docs/testing.md``): 64 leaves a margin of
    13 for rounding paths the draws missed, while an error of one part in ``10^12``
    (float64) or ``10^4`` (float32) away from the boundary fails.

    Example:
        >>> import torch
        >>> from hypergeo.testing import tolerance
        >>> tolerance(torch.float32)
        Tolerance(rtol=7.62939453125e-06, atol=7.62939453125e-06)
    """
    _check_dtype(dtype)
    eps = torch.finfo(dtype).eps
    factor = TOLERANCE_FACTOR.get(dtype, 64.0)
    return Tolerance(rtol=factor * eps, atol=factor * eps)


def boundary_depth(dtype: torch.dtype) -> float:
    """``k`` of the deepest boundary regime ``1 - 10**-k`` (6 in float64, 2.5 in float32)."""
    _check_dtype(dtype)
    return BOUNDARY_DEPTH.get(dtype, 2.5)


def assert_close(
    actual: Tensor,
    expected: Tensor,
    *,
    scale: float = 1.0,
    kappa: Tensor | float = 1.0,
    tol: Tolerance | None = None,
    msg: str = "",
) -> None:
    """Assert ``|actual - expected| <= kappa (atol * scale + rtol * |expected|)`` elementwise.

    ``tol`` defaults to :func:`tolerance` of ``expected.dtype``; ``scale`` is the model's
    length unit (``1/sqrt(c)`` on the ball of curvature ``-c``); ``kappa`` broadcasts against
    the tensors. Raises ``AssertionError`` with the worst element and its allowance.
    """
    if not isinstance(actual, Tensor) or not isinstance(expected, Tensor):
        raise ValueError("actual and expected must be tensors")
    tol = tolerance(expected.dtype) if tol is None else tol
    a, e = torch.broadcast_tensors(actual.detach().double(), expected.detach().double())
    k = torch.as_tensor(kappa, dtype=torch.float64)
    err = (a - e).abs()
    allowed = (k * (tol.atol * scale + tol.rtol * e.abs())).expand_as(err)
    bad = ~(err <= allowed)  # NaN counts as a failure
    if bool(bad.any()):
        ratio = torch.where(bad, err / allowed.clamp_min(1e-300), torch.zeros_like(err))
        ratio = torch.nan_to_num(ratio, nan=float("inf"))
        i = int(ratio.flatten().argmax())
        where = tuple(int(j) for j in torch.unravel_index(torch.tensor(i), err.shape))
        head = f"{msg}\n" if msg else ""
        raise AssertionError(
            f"{head}{int(bad.sum())} of {err.numel()} elements differ beyond tolerance; worst "
            f"at {where}: actual {a.flatten()[i].item():.17g}, expected "
            f"{e.flatten()[i].item():.17g}, |diff| {err.flatten()[i].item():.3g} > allowed "
            f"{allowed.flatten()[i].item():.3g} ({tol})"
        )
