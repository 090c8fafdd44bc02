"""``MobiusLinear``: the Möbius linear layer ``W (x) x (+) b`` of hyperbolic neural networks."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from ..manifolds import Manifold, PoincareBall
from ..manifolds import validation as V
from ..optim.parameter import ManifoldParameter
from ._checks import (
    check_features,
    check_gyro_manifold,
    check_on,
    check_positive_int,
)
from ._fused import exp0_add

__all__ = ["MobiusLinear"]


class MobiusLinear(nn.Module):
    r"""Möbius linear layer (Ganea et al., *Hyperbolic Neural Networks*, NeurIPS 2018).

    .. math::
        y = (W \otimes_c x) \oplus_c b, \qquad
        W \otimes_c x = \exp_0(W \log_0 x),

    on the Poincaré ball of curvature ``-c``, with the bias ``b`` a point of the ball (a
    :class:`~hypergeo.optim.ManifoldParameter`, trained with a Riemannian optimiser). With
    ``manifold=Euclidean()`` it is exactly ``nn.Linear``: ``y = W x + b``. Initialisation:
    ``W`` as ``nn.Linear``; ``b = 0``, the origin, as in HGCN (Chami et al., 2019) and HNN++
    (Shimizu et al., 2021). ``nn.Linear``'s bias, ``U(-1/sqrt(in), 1/sqrt(in))`` per coordinate,
    would have a tangent norm of about ``sqrt(out / (3 in))`` on the ball, i.e. start a
    ``3 -> 64`` layer at radius ``tanh(2.7) = 0.99``, where gradients fade and float32 loses
    digits. The bias is projected onto the ball in ``forward``, so it stays valid when a
    learnable curvature shrinks the ball.

    Args:
        in_features: input dimension ``D_in``.
        out_features: output dimension ``D_out``.
        manifold: ``PoincareBall(...)`` or ``Euclidean()``; points in and out lie on it.
        bias: learn the Möbius bias ``b``. Default ``True``.

    Shapes:
        ``x: (..., D_in)`` points ``-> (..., D_out)`` points.
    """

    def __init__(
        self, in_features: int, out_features: int, manifold: Manifold, bias: bool = True
    ) -> None:
        super().__init__()
        self.in_features = check_positive_int(in_features, "in_features")
        self.out_features = check_positive_int(out_features, "out_features")
        self.manifold = check_gyro_manifold(manifold, "MobiusLinear")
        self.weight = nn.Parameter(torch.empty(out_features, in_features))
        if bias:
            self.bias: ManifoldParameter | None = ManifoldParameter(
                torch.zeros(out_features), self.manifold
            )
        else:
            self.register_parameter("bias", None)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """``nn.Linear``'s weight initialisation; the bias at the origin."""
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))
        if self.bias is not None:
            nn.init.zeros_(self.bias)

    def forward(self, x: Tensor) -> Tensor:
        """Apply ``W (x) x (+) b`` to points ``x: (..., in_features)``."""
        check_features(x, "x", self.in_features, min_ndim=1, what="")
        M = self.manifold
        check_on(M, x, "x")
        with V.trusted():
            if isinstance(M, PoincareBall) and self.bias is not None:
                # exp_0(W log_0 x) (+) b on per-row scalars (the same maths as mobius_matvec
                # then mobius_add, in a few full-size passes)
                u = torch.nn.functional.linear(M.logmap0(x), self.weight)
                return exp0_add(u, M.project(self.bias), M._curv(u))
            h = M.mobius_matvec(self.weight, x)
            if self.bias is not None:
                h = M.mobius_add(h, M.project(self.bias))
            return h

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}({self.in_features}, {self.out_features}, "
            f"bias={self.bias is not None}, manifold={self.manifold!r})"
        )
