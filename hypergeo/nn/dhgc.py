"""``DHGC``: dynamic hyperbolic graph convolution (DHANet, ICCV 2023)."""

from __future__ import annotations

from collections.abc import Callable

from torch import Tensor, nn

from ..graph import knn_indices
from ..manifolds import Manifold
from ._checks import check_features, check_manifold, check_positive_int
from .activation import HypAct
from .aggregation import neighbour_midpoint
from .linear import MobiusLinear
from .mesh import faces_to_neighbours

__all__ = ["DHGC"]


class DHGC(nn.Module):
    r"""Dynamic hyperbolic graph convolution (Leng et al., *Dynamic Hyperbolic Attention
    Network for Fine Hand-object Reconstruction*, ICCV 2023, Sec. "Dynamic hyperbolic graph
    convolution").

    .. math::
        \mathcal N(i) = \operatorname{kNN}_k(x_i; \{x_j\}) \text{ by geodesic distance}, \quad
        x_i' = \sigma^{B}\Big(\operatorname{mid}_{j \in \mathcal N(i)}
            \big(W \otimes_c x_j \oplus_c b\big)\Big),

    with ``mid`` the Einstein midpoint, ``sigma^B = exp_0 o act o log_0`` (:class:`HypAct`)
    and the graph rebuilt from the current features in every layer (as DGCNN does in
    Euclidean space). ``N(i)`` contains ``i`` itself (its distance 0 makes it the first
    neighbour). With ``manifold=Euclidean()`` the layer is
    ``x_i' = act(mean_{j in N(i)} (W x_j + b))`` on the L2 kNN graph.

    A fixed graph replaces the dynamic one either per call (``idx``/``mask`` in
    :meth:`forward`) or for good (``faces=`` here: the mesh's 1-rings with self, padded and
    masked, see :func:`faces_to_neighbours`).

    Args:
        in_dim: input feature dimension ``D_in``.
        out_dim: output feature dimension ``D_out``.
        k: neighbours per vertex (the vertex included), ``1 <= k <= N``.
        manifold: ``PoincareBall(...)`` (curvature ``-c``, optionally learnable) or
            ``Euclidean()``; input points lie on it.
        act: the tangent-space non-linearity. Default ``nn.LeakyReLU(0.2)`` (DGCNN's).
        manifold_out: manifold of the output points (another curvature). Default
            ``manifold``.
        bias: Möbius bias in the transform. Default ``True``.
        faces: optional ``(F, 3)`` mesh faces: use their fixed 1-ring graph instead of kNN.

    Shapes:
        ``x: (B, N, D_in)`` points (any leading axes) ``-> (B, N, D_out)`` points;
        ``idx: (B or 1, N, K)`` int64, ``mask: (B or 1, N, K)`` bool.
    """

    def __init__(
        self,
        in_dim: int,
        out_dim: int,
        k: int,
        manifold: Manifold,
        act: nn.Module | Callable[[Tensor], Tensor] | None = None,
        manifold_out: Manifold | None = None,
        bias: bool = True,
        faces: Tensor | None = None,
    ) -> None:
        super().__init__()
        self.in_dim = check_positive_int(in_dim, "in_dim")
        self.out_dim = check_positive_int(out_dim, "out_dim")
        self.k = check_positive_int(k, "k")
        self.manifold = check_manifold(manifold)
        self.linear = MobiusLinear(in_dim, out_dim, self.manifold, bias=bias)
        self.act = HypAct(nn.LeakyReLU(0.2) if act is None else act, self.manifold, manifold_out)
        self.manifold_out = self.act.manifold_out
        if faces is not None:
            idx, mask = faces_to_neighbours(faces)
            self.register_buffer("graph_idx", idx, persistent=False)
            self.register_buffer("graph_mask", mask, persistent=False)
        else:
            self.graph_idx: Tensor | None = None
            self.graph_mask: Tensor | None = None

    def reset_parameters(self) -> None:
        """Re-initialise the Möbius transform."""
        self.linear.reset_parameters()

    def neighbours(self, x: Tensor) -> Tensor:
        """The dynamic graph: ``idx (..., N, k)`` of the geodesic kNN of ``x`` (self included)."""
        if self.k > x.shape[-2]:
            raise ValueError(
                f"k must be <= the number of points N = {x.shape[-2]} of x (shape "
                f"{tuple(x.shape)}), got k={self.k}"
            )
        return knn_indices(x.detach(), self.k, manifold=self.manifold, sort=False)

    def forward(self, x: Tensor, idx: Tensor | None = None, mask: Tensor | None = None) -> Tensor:
        """Convolve points ``x: (B, N, in_dim)``; ``idx``/``mask`` give a fixed graph."""
        check_features(x, "x", self.in_dim)
        if idx is None and mask is not None:
            raise ValueError("mask was given without idx; pass the neighbour indices too")
        if idx is None and self.graph_idx is not None:
            if self.graph_idx.shape[0] != x.shape[-2]:
                raise ValueError(
                    f"x must have N = {self.graph_idx.shape[0]} points (the mesh given as "
                    f"faces), got shape {tuple(x.shape)}"
                )
            idx, mask = self.graph_idx, self.graph_mask
        if idx is None:
            idx = self.neighbours(x)
        elif (
            not isinstance(idx, Tensor)
            or idx.dim() < 2
            or idx.shape[-2] != x.shape[-2]
            or idx.is_floating_point()
        ):
            got = tuple(idx.shape) if isinstance(idx, Tensor) else type(idx).__name__
            raise ValueError(
                f"idx must be integer neighbour indices of shape (B or 1, {x.shape[-2]}, K), "
                f"got {got}"
            )
        if mask is not None and (not isinstance(mask, Tensor) or mask.shape[-2:] != idx.shape[-2:]):
            got = tuple(mask.shape) if isinstance(mask, Tensor) else type(mask).__name__
            raise ValueError(f"mask must have the shape of idx {tuple(idx.shape)}, got {got}")
        h = self.linear(x)
        agg = neighbour_midpoint(h, idx, manifold=self.manifold, mask=mask)
        return self.act(agg)

    def __repr__(self) -> str:
        graph = "mesh" if self.graph_idx is not None else "dynamic"
        out = "" if self.manifold_out is self.manifold else f", manifold_out={self.manifold_out!r}"
        return (
            f"{type(self).__name__}({self.in_dim}, {self.out_dim}, k={self.k}, "
            f"manifold={self.manifold!r}{out}, act={self.act.act!r}, graph={graph})"
        )
