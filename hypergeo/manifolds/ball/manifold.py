"""``PoincareBall``: an ``nn.Module`` that owns a curvature and forwards to
:mod:`hypergeo.poincare`."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from .. import validation as V
from ..base import GyrovectorSpace, HyperbolicManifold, RowStep, _size
from ..neighbourhoods import Neighbourhoods
from ..numerics import wide_dtype
from ..precision import float32_math
from ..ranking import ConformalRanking
from ..signature import POINT, VECTOR, forward, method
from . import fused, kernels, rows
from . import math as P

__all__ = ["PoincareBall"]


class PoincareBall(HyperbolicManifold, GyrovectorSpace):
    r"""The Poincaré ball ``{x : c|x|^2 < 1}`` of curvature ``-c`` (radius ``1/sqrt(c)``).

    Args:
        c: positive curvature magnitude (the paper's ``c < 0`` is ``-c`` here). Default 1.
        learnable: make ``c`` a trainable parameter, stored as ``softplus(raw)`` with ``raw``
            initialised by the inverse softplus, so ``PoincareBall(0.7, learnable=True).c``
            is 0.7 at start and stays positive under any update.

    All methods are those of :mod:`hypergeo.poincare` without the ``c`` argument; points and
    tangent vectors are ``(..., D)``. A fixed curvature is kept as a Python float and cast to
    each input's dtype, so float64 inputs see ``c`` exactly; a learnable one follows the
    module's dtype and device (``.double()``, ``.to(device)``). The layer hooks use the fused
    kernels of :mod:`hypergeo.manifolds.ball.kernels` and the optimisers the per-row step of
    :mod:`hypergeo.manifolds.ball.rows`; a subclass that changes the maths overrides those
    hooks too (``row_step`` returning ``RowStep("generic")``).

    Example:
        >>> import torch, hypergeo
        >>> ball = hypergeo.PoincareBall(c=1.0)
        >>> x = ball.expmap0(torch.tensor([0.3, 0.4]))
        >>> round(float(ball.dist(x, torch.zeros(2))), 6)
        1.0
    """

    model = P.BALL

    # --- the functional core, one line each --------------------------------------------------

    mobius_add = forward(P.mobius_add)
    mobius_scalar_mul = forward(P.mobius_scalar_mul)
    mobius_matvec = forward(P.mobius_matvec)
    expmap = forward(P.expmap)
    logmap = forward(P.logmap)
    expmap0 = forward(P.expmap0)
    logmap0 = forward(P.logmap0)
    dist = forward(P.dist)
    dist0 = forward(P.dist0)
    cdist = forward(P.cdist)
    project = forward(P.project)
    lambda_x = forward(P.lambda_x)
    inner = forward(P.inner)
    norm = forward(P.norm)
    gyration = forward(P.gyration)
    transp = forward(P.transp)
    transp0 = forward(P.transp0)
    transp0back = forward(P.transp0back)
    egrad2rgrad = forward(P.egrad2rgrad)
    einstein_midpoint = forward(P.einstein_midpoint)
    poincare_to_klein = forward(P.poincare_to_klein)
    klein_to_poincare = forward(P.klein_to_poincare)
    dist2plane = forward(P.dist2plane)

    @method(x=POINT, v=VECTOR)
    def proju(self, x: Tensor, v: Tensor) -> Tensor:
        """The identity: every vector of ``R^D`` is tangent to the ball (``(..., D)``)."""
        return v.expand(torch.broadcast_shapes(x.shape, v.shape))

    def origin(
        self, *size: int, dtype: torch.dtype | None = None, device: torch.device | None = None
    ) -> Tensor:
        """The centre of the ball, zeros of shape ``size = (..., D)``."""
        return torch.zeros(_size(size), dtype=dtype, device=device)

    def orthonormal_at_origin(self, g: Tensor) -> Tensor:
        """``g / 2``: the metric at the origin is ``lambda_0^2 = 4`` times the Euclidean one."""
        return g / 2

    # --- hooks -------------------------------------------------------------------------------

    @float32_math
    def expmap0_features(self, v: Tensor) -> Tensor:
        """``exp_0(v)`` (:meth:`expmap0`); inside the library's trusted calls (the layers) the
        fused Function of :func:`hypergeo.manifolds.ball.fused.exp0` (the same values, a
        closed-form backward)."""
        if V.active():
            return self.expmap0(v)
        return fused.exp0(v, self.curvature(v))

    @float32_math
    def logmap0_features(self, x: Tensor) -> Tensor:
        """``log_0(x)`` (:meth:`logmap0`); inside the library's trusted calls the fused
        Function of :func:`hypergeo.manifolds.ball.fused.log0`."""
        if V.active():
            return self.logmap0(x)
        return fused.log0(x, self.curvature(x))

    def neighbour_ranking(self, like: Tensor) -> ConformalRanking:
        """``t = |x - y|^2 / L_y`` (:class:`~hypergeo.manifolds.ranking.ConformalRanking`)."""
        c = self.curvature(torch.empty((), dtype=wide_dtype(like), device=like.device))
        return ConformalRanking(c, P.CONFORMAL)

    @float32_math
    def bias_step(self, u: Tensor, bias: Tensor | None, log: bool = False) -> Tensor:
        """``exp_0(u) (+) b`` (or its ``log_0``) on per-row scalars
        (:func:`~hypergeo.manifolds.ball.kernels.exp0_add`, as the fused Function of
        :func:`~hypergeo.manifolds.ball.fused.exp0_add` for a curvature without grad); see
        :meth:`hypergeo.Manifold.bias_step`."""
        if bias is None:
            return u if log else fused.exp0(u, self.curvature(u))
        c = self.curvature(u)
        if not log:  # the bias's projection inside the fused Function
            return fused.exp0_add(u, bias.to(u.dtype), c)
        return kernels.exp0_add_log0(u, P._project(bias.to(u.dtype), c), c)

    @float32_math
    def linear(self, x: Tensor, weight: Tensor, bias: Tensor | None = None) -> Tensor:
        """``W (x) x (+) b``: ``mobius_matvec`` without a bias, else ``exp_0(W log_0 x) (+) b``
        on per-row scalars; see :meth:`hypergeo.Manifold.linear`."""
        c = self.curvature(x)
        if bias is None:
            return P._mobius_matvec(weight, x, c)
        with V.trusted():
            return self.bias_step(F.linear(fused.log0(x, c), weight), bias)

    @float32_math
    def from_curvature(self, x: Tensor, c: Tensor | float) -> Tensor:
        """``exp_0(log_0^{(c)} x)``: the point at the same distance from the origin on this ball
        as ``x`` on the ball of curvature ``-c``; see :meth:`hypergeo.Manifold.from_curvature`."""
        old = torch.as_tensor(c, dtype=x.dtype, device=x.device)
        return P._expmap0(P._logmap0(x, old), self.curvature(x))

    def transp_from_curvature(self, x: Tensor, y: Tensor, v: Tensor, c: Tensor | float) -> Tensor:
        """``(lambda_x^{(c)} / lambda_y) v``: the ball's transports to and from the origin
        are the conformal rescalings ``P_{x->0} v = (lambda_x / 2) v``; see
        :meth:`hypergeo.Manifold.transp_from_curvature`."""
        old = torch.as_tensor(c, dtype=x.dtype, device=x.device)
        new = self.curvature(y)
        # lambda_x / lambda_y = (1 - c'|y|^2) / (1 - c|x|^2)
        num = 1 - new * (y * y).sum(-1, keepdim=True)
        den = 1 - old * (x * x).sum(-1, keepdim=True)
        return v * (num / den)

    def neighbourhood_midpoint(self, x: Tensor, nb: Neighbourhoods) -> Tensor:
        """The Einstein midpoint of every neighbourhood from per-point sums
        (:func:`~hypergeo.manifolds.ball.kernels.midpoint_ball`; its steps the fused
        Functions of :func:`~hypergeo.manifolds.ball.fused.midpoint` for a curvature without
        grad)."""
        return fused.midpoint(x, nb, self.curvature(x))

    @float32_math
    def mlr_logits(self, x: Tensor, p: Tensor, a: Tensor) -> Tensor:
        """Ganea's gyroplane logits (:func:`hypergeo.poincare.mlr_logits`'s kernel)."""
        return P._mlr_logits(x, p, a, self.curvature(x).reshape(()))

    def row_step(self) -> RowStep:
        """The fused per-row kernels of :mod:`hypergeo.manifolds.ball.rows`; ``c`` a float
        when fixed (cast by each op to the rows' dtype), else the detached parameter."""
        return self._fused_row_step(rows.adam_rows, rows.sgd_rows)
