"""``MobiusLinear``: the Möbius linear layer ``W (x) x (+) b`` of hyperbolic neural networks."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from ..manifolds import GyrovectorSpace, Lorentz, Manifold, PoincareBall
from ..manifolds import validation as V
from ..optim.parameter import ManifoldParameter
from ._checks import (
    check_features,
    check_manifold,
    check_on,
    check_positive_int,
)
from ._fused import exp0_add, kernel_for
from ._fused_lorentz import exp0_transport, exp0_transport_log0

__all__ = ["MobiusLinear", "tangent_bias", "tangent_linear"]


#: Fused bias steps ``(y, log_0 y)`` of ``y = exp_h(P_{0->h}(log_0 b))``, ``h = exp_0(u)``,
#: from the features ``u``, by model (:func:`~hypergeo.nn._fused.kernel_for`).
_BIAS_KERNELS = {Lorentz: (exp0_transport, exp0_transport_log0)}


def tangent_bias(manifold: Manifold, u: Tensor, bias: Tensor | None, log: bool = False) -> Tensor:
    r"""``y = exp_h(P_{0->h}(log_0 b))`` with ``h = exp_0(u)`` for Euclidean features ``u:
    (..., D)`` and a bias point ``b``, as points ``(..., ambient(D))`` or, with ``log``, as the
    features ``log_0(y)``. On the hyperboloid a closed form on per-row scalars
    (:func:`~hypergeo.nn._fused_lorentz.exp0_transport`: accurate far from the origin, where the
    ambient chain ``expmap0``, ``transp0``, ``expmap`` loses a tangent's perpendicular part
    next to its ``cosh``-stretched radial one); other models chain their maps."""
    if bias is None:
        return u if log else manifold.expmap0_features(u)
    b = manifold.project(bias)
    kernels = kernel_for(_BIAS_KERNELS, manifold)
    if kernels is not None:
        return kernels[int(log)](u, b, manifold._curv(u))
    h = manifold.expmap0_features(u)
    y = manifold.expmap(h, manifold.transp0(h, manifold.logmap0(b).expand_as(h)))
    return manifold.logmap0_features(y) if log else y


def tangent_linear(manifold: Manifold, weight: Tensor, x: Tensor, bias: Tensor | None) -> Tensor:
    r"""The Möbius linear map in its tangent-at-origin form, for any model.

    ``h = exp_0(W log_0 x)``, ``y = exp_h(P_{0->h}(log_0 b))``, which on the ball is exactly
    ``(W (x) x) (+) b`` (Möbius addition ``h (+) b = exp_h(P_{0->h} log_0 b)``, Ganea et al.
    2018) and on the hyperboloid the same geodesic
    construction (the same points, read in the other model). ``W`` acts on the Euclidean
    features of :meth:`~hypergeo.Manifold.logmap0_features`; a linear map commutes with
    the factor 2 between the models' origin tangents, so the matrix product part gives the
    same point in both. ``x: (..., ambient(D_in))``, ``weight: (D_out, D_in)``, ``bias`` a
    point ``(ambient(D_out),)`` or ``None`` ``-> (..., ambient(D_out))``; the bias step is
    :func:`tangent_bias`.
    """
    u = torch.nn.functional.linear(manifold.logmap0_features(x), weight)
    return tangent_bias(manifold, u, bias)


class MobiusLinear(nn.Module):
    r"""Möbius linear layer (Ganea et al., *Hyperbolic Neural Networks*, NeurIPS 2018).

    .. math::
        y = (W \otimes_c x) \oplus_c b, \qquad
        W \otimes_c x = \exp_0(W \log_0 x),

    on the Poincaré ball of curvature ``-c``, with the bias ``b`` a point of the ball (a
    :class:`~hypergeo.optim.ManifoldParameter`, trained with a Riemannian optimiser). With
    ``manifold=Euclidean()`` it is exactly ``nn.Linear``: ``y = W x + b``. On the hyperboloid
    (:class:`~hypergeo.Lorentz`, points ``(..., D+1)``) it is the tangent-at-origin form
    ``exp_h(P_{0->h}(log_0 b))``, ``h = exp_0(W log_0 x)`` (:func:`tangent_linear`), the
    same map as on the ball: with the same ``W`` and the bias converted
    (``Lorentz.from_ball``), the outputs are the converted ball outputs. Initialisation:
    ``W`` as ``nn.Linear``; ``b = 0``, the origin, as in HGCN (Chami et al., 2019) and HNN++
    (Shimizu et al., 2021). ``nn.Linear``'s bias, ``U(-1/sqrt(in), 1/sqrt(in))`` per coordinate,
    would have a tangent norm of about ``sqrt(out / (3 in))`` on the ball, i.e. start a
    ``3 -> 64`` layer at radius ``tanh(2.7) = 0.99``, where gradients fade and float32 loses
    digits. The bias is projected onto the ball in ``forward``, so it stays valid when a
    learnable curvature shrinks the ball.

    Args:
        in_features: input dimension ``D_in``.
        out_features: output dimension ``D_out``.
        manifold: ``PoincareBall(...)``, ``Lorentz(...)`` or ``Euclidean()``; points in and
            out lie on it.
        bias: learn the Möbius bias ``b``. Default ``True``.

    Shapes:
        ``x: (..., D_in)`` points ``-> (..., D_out)`` points (``(..., D_in + 1) -> (...,
        D_out + 1)`` on the hyperboloid: sizes count the dimension of the space).

    Example:
        >>> import torch, hypergeo
        >>> H = hypergeo.Lorentz()
        >>> lin = hypergeo.nn.MobiusLinear(3, 5, H)
        >>> lin(H.expmap0_features(torch.randn(10, 3))).shape
        torch.Size([10, 6])
    """

    def __init__(
        self, in_features: int, out_features: int, manifold: Manifold, bias: bool = True
    ) -> None:
        super().__init__()
        self.in_features = check_positive_int(in_features, "in_features")
        self.out_features = check_positive_int(out_features, "out_features")
        self.manifold = check_manifold(manifold)
        self.weight = nn.Parameter(torch.empty(out_features, in_features))
        if bias:
            self.bias: ManifoldParameter | None = ManifoldParameter(
                self.manifold.origin(self.manifold.ambient_dim(out_features)).detach(),
                self.manifold,
            )
        else:
            self.register_parameter("bias", None)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """``nn.Linear``'s weight initialisation; the bias at the origin."""
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))
        if self.bias is not None:
            with torch.no_grad():
                self.bias.copy_(self.manifold.origin(self.bias.shape, dtype=self.bias.dtype))

    def forward(self, x: Tensor) -> Tensor:
        """Apply ``W (x) x (+) b`` to points ``x: (..., in_features)`` (``in_features + 1``
        coordinates on the hyperboloid)."""
        M = self.manifold
        check_features(x, "x", M.ambient_dim(self.in_features), min_ndim=1, what="")
        check_on(M, x, "x")
        with V.trusted():
            if not isinstance(M, GyrovectorSpace):
                return tangent_linear(M, self.weight, x, self.bias)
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
