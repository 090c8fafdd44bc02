"""``PoincareMLR``: hyperbolic multinomial logistic regression, the classifier on the ball."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from ..manifolds import Lorentz, Manifold, PoincareBall
from ..manifolds import lorentz as L
from ..manifolds import poincare as P
from ..manifolds import validation as V
from ..optim.parameter import ManifoldParameter
from ._checks import check_features, check_manifold, check_on, check_positive_int

__all__ = ["PoincareMLR", "hyperboloid_mlr_logits"]


def hyperboloid_mlr_logits(x: Tensor, p: Tensor, a: Tensor, c: Tensor) -> Tensor:
    r"""Ganea's MLR logits on the hyperboloid: ``zeta_k(x) = 2 |a_k| d_signed(x, H_k)``.

    The hyperplane through ``p_k`` with unit normal ``n_k = P_{o -> p_k}((0, a_k)) / |a_k|``
    is ``H_k = {y : <y, n_k>_L = 0}`` and ``d_signed(x, H_k) = asinh(s <x, n_k>_L) / s``
    (geodesics from ``p_k`` along ``n_k`` reach ``<x, n_k>_L = sinh(s t) / s``). The same
    gyroplane as :class:`PoincareMLR`'s on the ball for ``p_k`` converted and the same
    normal ``a_k`` (a direction at the origin: the models' factor 2 at the origin cancels in
    ``n_k``), so the logits equal the ball's. ``<x, n_k>_L`` is one matrix product, in
    float64 for lower-precision inputs (its terms are as large as ``x0 n_k0``). ``x: (...,
    D+1)``, ``p: (K, D+1)``, ``a: (K, D)``, ``c`` 0-d ``-> (..., K)``.
    """
    wide = x.dtype if x.device.type == "mps" else torch.float64
    cw = c.to(wide)
    s = cw.sqrt()
    u = torch.cat([torch.zeros_like(a[:, :1]), a], dim=-1)
    n = L._transp0(p, u, c).to(wide)  # (K, D+1), tangent at p_k, |n_k| = |a_k|
    an = torch.linalg.vector_norm(a, dim=-1).to(wide).clamp_min(torch.finfo(a.dtype).tiny)
    xs = x[..., 1:].to(wide)
    x0 = torch.sqrt(1.0 / cw + (xs * xs).sum(dim=-1, keepdim=True))  # from the spatial part
    with P._full_precision_matmul():
        ip = xs @ n[:, 1:].T - x0 * n[:, 0]  # <x, n_k>_L, (..., K)
    return (2.0 * an * torch.asinh(s * ip / an) / s).to(x.dtype)


class PoincareMLR(nn.Module):
    r"""Hyperbolic multinomial logistic regression (Ganea et al., *Hyperbolic Neural
    Networks*, NeurIPS 2018, Sec. 3.1): one gyroplane per class, logits = scaled signed
    distances to the planes.

    .. math::
        \zeta_k(x) = \frac{\lambda_{p_k} |a_k|}{\sqrt c}
            \operatorname{asinh}\Big(\frac{2\sqrt c\,\langle -p_k \oplus_c x, a_k\rangle}
            {(1 - c|-p_k \oplus_c x|^2)\,|a_k|}\Big),
        \qquad a_k = \tfrac{\lambda_0}{\lambda_{p_k}} a'_k,

    on the Poincaré ball of curvature ``-c``, with the offset ``p_k`` a point of the ball
    (:attr:`offset`, a :class:`~hypergeo.optim.ManifoldParameter`) and the normal ``a'_k`` a
    tangent vector at the origin (:attr:`normal`, a plain parameter) transported to ``p_k``,
    as in Ganea et al.'s parametrisation: then ``lambda_{p_k}|a_k| = 2|a'_k|`` and
    ``zeta_k(x) = 2|a'_k| d_signed(x, H_k)``. Each class has its own ``p_k`` and ``a'_k``
    (``2 D`` numbers; HNN++'s (Shimizu et al., ICLR 2021) reparametrisation with ``p_k``
    along ``a_k`` spans the same planes with ``D + 1``). Evaluated by
    :func:`hypergeo.poincare.mlr_logits`: the Möbius denominator cancels in closed form, the
    ``asinh`` takes ``2s(L_p <x - p, a_hat> - c|x - p|^2 <p, a_hat>) / (L_p L_x)``, so the
    logits stay accurate in float32 up to the boundary. Logits are returned, for
    ``F.cross_entropy``.

    With ``manifold=Lorentz()`` (points ``(..., D+1)``, offsets ``p_k`` points of the
    hyperboloid) the same gyroplanes are evaluated natively (:func:`hyperboloid_mlr_logits`):
    the logits equal the ball's for converted inputs and offsets and the same normals.

    With ``manifold=Euclidean()`` it is the affine layer ``zeta_k(x) = <x - p_k, a'_k>``
    (``nn.Linear`` with weight ``a'`` and bias ``-<a'_k, p_k>``), Ganea's Euclidean MLR; on
    the ball ``c -> 0`` gives ``4 <x - p_k, a'_k>`` (``lambda_0^2 = 4``, the factor the flat
    space does not carry, as for distances). Initialisation: ``a'`` as ``nn.Linear``'s weight,
    ``p = 0`` (planes through the origin; ``Euclidean()`` starts as ``nn.Linear`` with a zero
    bias). ``p`` is projected onto the ball in ``forward`` (a learnable curvature may shrink
    it). Inputs are checked (finite, on the ball) once and named.

    Args:
        in_dim: input dimension ``D``.
        num_classes: number of classes ``K``.
        manifold: ``PoincareBall(...)``, ``Lorentz(...)`` or ``Euclidean()``; inputs lie on
            it.
        bias: learn the offsets ``p_k``; ``False`` keeps every plane through the origin.
            Default ``True``.

    Shapes:
        ``x: (..., D)`` points (``(..., D + 1)`` on the hyperboloid) ``-> (..., K)`` logits.

    Example:
        >>> import torch, hypergeo
        >>> ball = hypergeo.PoincareBall()
        >>> mlr = hypergeo.nn.PoincareMLR(16, 5, ball)
        >>> logits = mlr(ball.expmap0(torch.randn(8, 16)))
        >>> logits.shape
        torch.Size([8, 5])
    """

    def __init__(
        self, in_dim: int, num_classes: int, manifold: Manifold, bias: bool = True
    ) -> None:
        super().__init__()
        self.in_dim = check_positive_int(in_dim, "in_dim")
        self.num_classes = check_positive_int(num_classes, "num_classes")
        self.manifold = check_manifold(manifold)
        if not (self.manifold.is_flat or isinstance(self.manifold, PoincareBall | Lorentz)):
            raise ValueError(
                f"manifold must be a PoincareBall, Lorentz or Euclidean() for PoincareMLR, got "
                f"{type(self.manifold).__name__}"
            )
        self.normal = nn.Parameter(torch.empty(num_classes, in_dim))
        if bias:
            origin = self.manifold.origin(num_classes, self.manifold.ambient_dim(in_dim))
            self.offset: ManifoldParameter | None = ManifoldParameter(
                origin.detach(), self.manifold
            )
        else:
            self.register_parameter("offset", None)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """``nn.Linear``'s weight initialisation for the normals; offsets at the origin."""
        nn.init.kaiming_uniform_(self.normal, a=math.sqrt(5))
        if self.offset is not None:
            with torch.no_grad():
                self.offset.copy_(self.manifold.origin(self.offset.shape, dtype=self.offset.dtype))

    def _offset(self, like: Tensor) -> Tensor:
        if self.offset is None:
            n = self.manifold.ambient_dim(self.in_dim)
            return self.manifold.origin(self.num_classes, n, dtype=like.dtype, device=like.device)
        return self.manifold.project(self.offset)

    def forward(self, x: Tensor) -> Tensor:
        """Logits ``(..., K)`` of points ``x: (..., in_dim)``."""
        M = self.manifold
        check_features(x, "x", M.ambient_dim(self.in_dim), min_ndim=1, what="")
        check_on(M, x, "x")
        with V.trusted():
            p = self._offset(x)
            if M.is_flat:
                bias = None if self.offset is None else -(self.normal * p).sum(-1)
                return nn.functional.linear(x, self.normal, bias)
            c = M._curv(x).reshape(())
            if isinstance(M, Lorentz):
                return hyperboloid_mlr_logits(x, p, self.normal, c)
            return P._mlr_logits(x, p, self.normal, c)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}({self.in_dim}, {self.num_classes}, "
            f"bias={self.offset is not None}, manifold={self.manifold!r})"
        )
