"""``DHGC``: dynamic hyperbolic graph convolution (DHANet, ICCV 2023)."""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor, nn

from ..graph import knn_graph, knn_indices
from ..graph.batch import check_batch, check_edge_index
from ..manifolds import Manifold
from ..manifolds import validation as V
from ._checks import (
    check_features,
    check_manifold,
    check_on,
    check_positive_int,
)
from .activation import HypAct
from .aggregation import edge_midpoint, neighbour_midpoint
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
    and the graph rebuilt from the current features in every layer (as DGCNN /
    ``torch_geometric.nn.DynamicEdgeConv`` do in Euclidean space). ``N(i)`` contains ``i``
    itself (its distance 0 makes it the first neighbour). With ``manifold=Euclidean()`` the
    layer is ``x_i' = act(mean_{j in N(i)} (W x_j + b))`` on the L2 kNN graph. With
    ``manifold=Lorentz()`` (points ``(..., D+1)``, time coordinate first) every step is the
    same map read on the hyperboloid: the geodesic kNN, the tangent form of the Möbius
    transform (:func:`~hypergeo.nn.linear.tangent_linear`), the Lorentzian centroid (the
    Einstein midpoint's point) and :class:`HypAct` on the Euclidean features; for a
    positively homogeneous ``act`` (the default LeakyReLU) the layer on ``Lorentz(c)``
    equals the layer on ``PoincareBall(c)`` on the converted points.

    The graph, per call (:meth:`forward`), in PyTorch Geometric's layouts:

    - **dynamic, dense**: ``x: (B, N, D_in)`` (any leading axes), kNN within each cloud;
      ``point_mask: (B, N)`` bool marks the real points of padded clouds (padding is never a
      neighbour and its output rows are the origin).
    - **dynamic, ragged** (``DynamicEdgeConv(x, batch)``): ``x: (P, D_in)`` with
      ``batch: (P,)`` int64 graph ids in any order; kNN within each graph only.
    - **given graph** (``EdgeConv(x, edge_index)``): ``edge_index: (2, E)`` int64, messages
      from ``edge_index[0]`` to ``edge_index[1]``; each node's own message is included
      (``add_self_loops=True``, the dynamic graph's self-neighbour): a hyperbolic GCN on any
      fixed graph (citation graphs, meshes, trees). Leading axes of ``x`` share the graph.
    - **given neighbour lists**: ``idx: (B or 1, N, K)`` int64 with ``mask`` (as produced by
      :func:`hypergeo.graph.edge_index_to_neighbours`), or a fixed mesh (``faces=`` here).

    On the dynamic graphs a graph with fewer than ``k`` points gives each point all points of
    its graph (PyG's convention for ``knn_graph``).

    Args:
        in_dim: input feature dimension ``D_in`` (the dimension of the space: points of the
            hyperboloid have ``D_in + 1`` coordinates).
        out_dim: output feature dimension ``D_out``.
        k: neighbours per point of the dynamic graph (the point included), or ``None`` for a
            layer used only on given graphs.
        manifold: ``PoincareBall(...)`` or ``Lorentz(...)`` (curvature ``-c``, optionally
            learnable) or ``Euclidean()``; input points lie on it.
        act: the tangent-space non-linearity. Default ``nn.LeakyReLU(0.2)`` (DGCNN's).
        manifold_out: manifold of the output points (another curvature). Default
            ``manifold``.
        bias: Möbius bias in the transform. Default ``True``.
        faces: optional ``(F, 3)`` mesh faces: use their fixed 1-ring graph instead of kNN.
        add_self_loops: add each node's self loop to a given ``edge_index`` where it has
            none. Default ``True``.

    Shapes:
        ``x: (..., N, D_in)`` or ``(P, D_in)`` points ``-> (..., N, D_out)`` / ``(P, D_out)``
        points.

    Example:
        >>> import torch, hypergeo
        >>> ball = hypergeo.PoincareBall()
        >>> conv = hypergeo.nn.DHGC(3, 16, k=4, manifold=ball)
        >>> x = ball.expmap0(0.3 * torch.randn(10, 3))  # two graphs, PyG layout
        >>> conv(x, batch=torch.tensor([0] * 6 + [1] * 4)).shape
        torch.Size([10, 16])
        >>> edge_index = torch.tensor([[0, 1, 2], [1, 2, 0]])  # a fixed graph
        >>> conv(x[:3], edge_index).shape
        torch.Size([3, 16])
    """

    def __init__(
        self,
        in_dim: int,
        out_dim: int,
        k: int | None,
        manifold: Manifold,
        act: nn.Module | Callable[[Tensor], Tensor] | None = None,
        manifold_out: Manifold | None = None,
        bias: bool = True,
        faces: Tensor | None = None,
        add_self_loops: bool = True,
    ) -> None:
        super().__init__()
        self.in_dim = check_positive_int(in_dim, "in_dim")
        self.out_dim = check_positive_int(out_dim, "out_dim")
        self.k = None if k is None else check_positive_int(k, "k")
        self.manifold = check_manifold(manifold)
        self.add_self_loops = bool(add_self_loops)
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

    def _k(self) -> int:
        if self.k is None:
            raise ValueError(
                "this DHGC was built with k=None (given graphs only): pass edge_index= or "
                "idx=, or build it with k for the dynamic kNN graph"
            )
        return self.k

    def neighbours(self, x: Tensor) -> Tensor:
        """The dynamic graph: ``idx (..., N, k)`` of the geodesic kNN of ``x`` (self included)."""
        return knn_indices(x.detach(), self._dense_k(x), manifold=self.manifold, sort=False)

    def _dense_k(self, x: Tensor) -> int:
        k = self._k()
        if k > x.shape[-2]:
            raise ValueError(
                f"k must be <= the number of points N = {x.shape[-2]} of x (shape "
                f"{tuple(x.shape)}), got k={k}; pass point_mask or batch for clouds of "
                f"different sizes"
            )
        return k

    def forward(
        self,
        x: Tensor,
        edge_index: Tensor | None = None,
        batch: Tensor | None = None,
        *,
        idx: Tensor | None = None,
        mask: Tensor | None = None,
        point_mask: Tensor | None = None,
    ) -> Tensor:
        """Convolve points ``x``; the graph is dynamic unless ``edge_index`` / ``idx`` /
        ``faces`` give one (see the class docstring for the layouts)."""
        check_features(x, "x", self.manifold.ambient_dim(self.in_dim), min_ndim=2)
        given = [
            n
            for n, v in (
                ("edge_index", edge_index),
                ("batch", batch),
                ("idx", idx),
                ("point_mask", point_mask),
            )
            if v is not None
        ]
        if len(given) > 1:
            raise ValueError(
                f"pass at most one of edge_index, batch, idx and point_mask, got {given} "
                "(a given graph needs no batch: its edges never cross graphs)"
            )
        if mask is not None and idx is None:
            raise ValueError("mask was given without idx; pass the neighbour indices too")
        if point_mask is not None:  # the padding may hold anything: only real points checked
            return self._masked(x, point_mask)
        check_on(self.manifold, x, "x")
        with V.trusted():
            if edge_index is not None:
                e, w = self._given_edges(x, edge_index)
                return self._aggregate_edges(x, e, w)
            if batch is not None:  # the search called here: one graph break when compiled
                e = knn_graph(
                    x.detach(), self._k(), self._batch(x, batch), True, manifold=self.manifold
                )
                return self._aggregate_edges(x, e, None)
            if idx is None and self.graph_idx is not None:
                if self.graph_idx.shape[0] != x.shape[-2]:
                    raise ValueError(
                        f"x must have N = {self.graph_idx.shape[0]} points (the mesh given as "
                        f"faces), got shape {tuple(x.shape)}"
                    )
                idx, mask = self.graph_idx, self.graph_mask
            elif idx is None:  # the search called here: one graph break when compiled
                idx = knn_indices(x.detach(), self._dense_k(x), manifold=self.manifold, sort=False)
            else:
                idx, mask = self._check_idx(x, idx, mask)
            return self.act(
                neighbour_midpoint(self.linear(x), idx, manifold=self.manifold, mask=mask)
            )

    def _check_idx(
        self, x: Tensor, idx: Tensor, mask: Tensor | None
    ) -> tuple[Tensor, Tensor | None]:
        N = x.shape[-2]
        if (
            not isinstance(idx, Tensor)
            or idx.dim() < 2
            or idx.shape[-2] != N
            or idx.is_floating_point()
            or idx.dtype == torch.bool
        ):
            got = (
                f"shape {tuple(idx.shape)}, dtype {idx.dtype}"
                if isinstance(idx, Tensor)
                else type(idx).__name__
            )
            raise ValueError(
                f"idx must be integer neighbour indices of shape (B or 1, {N}, K) for x of shape "
                f"{tuple(x.shape)}, got {got}"
            )
        if V.eager() and idx.numel() and (int(idx.min()) < 0 or int(idx.max()) >= N):
            raise ValueError(
                f"idx must hold point indices in [0, {N}) for x of shape {tuple(x.shape)}, got "
                f"values in [{int(idx.min())}, {int(idx.max())}]"
            )
        if mask is not None and (
            not isinstance(mask, Tensor)
            or mask.dtype != torch.bool
            or mask.shape[-2:] != idx.shape[-2:]
        ):
            got = (
                f"{mask.dtype} {tuple(mask.shape)}"
                if isinstance(mask, Tensor)
                else type(mask).__name__
            )
            raise ValueError(
                f"mask must be a bool tensor of idx's shape {tuple(idx.shape)}, got {got}"
            )
        return idx.to(torch.int64), mask

    def _given_edges(self, x: Tensor, edge_index: Tensor) -> tuple[Tensor, Tensor | None]:
        """The validated edge list, with self loops (as weights: see below) if asked for."""
        N = x.shape[-2]
        e = check_edge_index(edge_index, N)
        if not self.add_self_loops:
            return e, None
        # add_remaining_self_loops without data-dependent shapes: every node's loop is
        # appended and the given ones get weight 0 (the same midpoint)
        loops = torch.arange(N, device=e.device)
        weights = torch.cat([(e[0] != e[1]).to(x.dtype), torch.ones_like(loops, dtype=x.dtype)])
        return torch.cat([e, loops.expand(2, N)], dim=1), weights

    def _aggregate_edges(self, x: Tensor, e: Tensor, w: Tensor | None) -> Tensor:
        return self.act(edge_midpoint(self.linear(x), e, manifold=self.manifold, weights=w))

    def _batch(self, x: Tensor, batch: Tensor) -> Tensor:
        if x.dim() != 2:
            raise ValueError(
                f"x must have shape (P, {self.manifold.ambient_dim(self.in_dim)}) (flat points of "
                "all graphs) with batch, "
                f"got {tuple(x.shape)}; dense clouds (B, N, D) take point_mask instead"
            )
        return check_batch(batch, x.shape[0], x.device)

    def _masked(self, x: Tensor, point_mask: Tensor) -> Tensor:
        if (
            not isinstance(point_mask, Tensor)
            or point_mask.dtype != torch.bool
            or point_mask.shape != x.shape[:-1]
        ):
            got = (
                f"{point_mask.dtype} {tuple(point_mask.shape)}"
                if isinstance(point_mask, Tensor)
                else type(point_mask).__name__
            )
            raise ValueError(
                f"point_mask must be a bool tensor of shape x.shape[:-1] = {tuple(x.shape[:-1])}, "
                f"got {got}"
            )
        # the real points as a flat ragged batch, convolved, and put back (padding: origin)
        lead = point_mask.shape[:-1]
        cloud = torch.arange(point_mask[..., 0].numel(), device=x.device).view(lead)
        cloud = cloud.unsqueeze(-1).expand(point_mask.shape)[point_mask]
        real = check_on(self.manifold, x[point_mask], "x")
        with V.trusted():
            e = knn_graph(real.detach(), self._k(), cloud, True, manifold=self.manifold)
            out = self._aggregate_edges(real, e, None)
        pad = self.manifold_out.origin(
            *x.shape[:-1], out.shape[-1], dtype=out.dtype, device=out.device
        )
        return pad.detach().index_put((point_mask,), out)

    def __repr__(self) -> str:
        graph = "mesh" if self.graph_idx is not None else "dynamic"
        out = "" if self.manifold_out is self.manifold else f", manifold_out={self.manifold_out!r}"
        return (
            f"{type(self).__name__}({self.in_dim}, {self.out_dim}, k={self.k}, "
            f"manifold={self.manifold!r}{out}, act={self.act.act!r}, graph={graph})"
        )
