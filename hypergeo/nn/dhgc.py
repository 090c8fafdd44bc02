"""``DHGC``: dynamic hyperbolic graph convolution (DHANet, ICCV 2023): build the kNN graph,
then convolve with the core of :class:`~hypergeo.nn.HGCNConv`."""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torch import Tensor, nn

from ..graph import knn_graph, knn_indices
from ..graph.batch import check_batch, check_device, check_edge_index
from ..graph.neighbourhoods import DenseNeighbourhoods, EdgeList
from ..manifolds import Manifold
from ..manifolds import validation as V
from ._checks import check_features, check_on, check_positive_int, renamed
from ._graph_cache import context_of
from ._precision import as_float32, check_inputs
from .conv import Graph, HGCNConv, _check_weights, gcn_edges
from .mesh import faces_to_neighbours

__all__ = ["DHGC"]


class DHGC(HGCNConv):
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
    transform (the manifold's :meth:`~hypergeo.Manifold.linear`), the Lorentzian centroid (the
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

    On the dynamic graphs (dense, ragged or padded) a graph with fewer than ``k`` points gives
    each point all points of its graph (PyG's convention for ``knn_graph``); empty inputs (no
    points, no edges, only padding) give empty outputs of the matching shape.

    The layer is "build the graph, then convolve" (PyG's ``DynamicEdgeConv`` over
    ``EdgeConv``): :meth:`graph` builds the neighbourhoods of the call's layout, and the
    convolution is :class:`HGCNConv`'s core with the midpoint aggregation (DHGC is an
    :class:`HGCNConv` with ``aggr="midpoint"``, no normalisation, the graph's own self loops).

    Args:
        in_channels: input dimension ``D_in`` (the dimension of the space: points of the
            hyperboloid have ``D_in + 1`` coordinates). (``in_dim=``: deprecated name.)
        out_channels: output dimension ``D_out``. (``out_dim=``: deprecated name.)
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
            none (a given loop keeps its weight). Default ``True``.
        cached: reuse the prepared given graph while called with the same, unmodified
            ``edge_index`` / ``edge_weight`` tensors (:class:`HGCNConv`'s ``cached``).
            Default ``False``.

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

    @renamed(in_dim="in_channels", out_dim="out_channels")
    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        k: int | None,
        manifold: Manifold,
        act: nn.Module | Callable[[Tensor], Tensor] | None = None,
        manifold_out: Manifold | None = None,
        bias: bool = True,
        faces: Tensor | None = None,
        add_self_loops: bool = True,
        cached: bool = False,
    ) -> None:
        super().__init__(
            in_channels,
            out_channels,
            manifold,
            manifold_out=manifold_out,
            act=nn.LeakyReLU(0.2) if act is None else act,
            aggr="midpoint",
            bias=bias,
            add_self_loops=add_self_loops,
            normalize=None,
            cached=cached,
        )
        self.k = None if k is None else check_positive_int(k, "k")
        if faces is not None:
            idx, mask = faces_to_neighbours(faces)
            self.register_buffer("graph_idx", idx, persistent=False)
            self.register_buffer("graph_mask", mask, persistent=False)
        else:
            self.graph_idx: Tensor | None = None
            self.graph_mask: Tensor | None = None

    @property
    def in_dim(self) -> int:
        """Deprecated name of :attr:`in_channels`."""
        return self.in_channels

    @property
    def out_dim(self) -> int:
        """Deprecated name of :attr:`out_channels`."""
        return self.out_channels

    def _k(self) -> int:
        if self.k is None:
            raise ValueError(
                "this DHGC was built with k=None (given graphs only): pass edge_index= or "
                "idx=, or build it with k for the dynamic kNN graph"
            )
        return self.k

    @V.eager_only
    def neighbours(self, x: Tensor) -> Tensor:
        """The dense dynamic graph: ``idx (..., N, min(k, N))`` of the geodesic kNN of ``x``
        (self included; a cloud of ``N < k`` points gives each point all ``N``, as PyG does)."""
        k = min(self._k(), x.shape[-2])
        if k == 0:  # no points: no neighbours (a width of 1 keeps the layout (..., 0, k))
            return torch.zeros(*x.shape[:-1], 1, dtype=torch.int64, device=x.device)
        return knn_indices(x.detach(), k, manifold=self.manifold, sort=False)

    def forward(
        self,
        x: Tensor,
        edge_index: Tensor | None = None,
        batch: Tensor | None = None,
        *,
        edge_weight: Tensor | None = None,
        idx: Tensor | None = None,
        mask: Tensor | None = None,
        point_mask: Tensor | None = None,
    ) -> Tensor:
        """Convolve points ``x`` over the graph of the call's layout (the class docstring):
        :meth:`graph`, then the convolution (:meth:`HGCNConv.propagate`)."""
        half = check_inputs(self.linear.weight, ("x", x))
        if half is not None:
            return as_float32(
                self,
                half,
                x,
                edge_index,
                batch,
                edge_weight=edge_weight,
                idx=idx,
                mask=mask,
                point_mask=point_mask,
            )
        check_features(x, "x", self.manifold.ambient_dim(self.in_channels), min_ndim=2)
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
        if edge_weight is not None and edge_index is None:
            raise ValueError("edge_weight was given without edge_index; pass the edges too")
        if point_mask is not None:  # the padding may hold anything: only real points checked
            return self._masked(x, point_mask)
        check_on(self.manifold, x, "x")
        if edge_index is None and idx is None and self.graph_idx is None:
            # the dynamic graph, searched in this frame: one graph break when compiled
            graph = self._knn_edges(x, batch) if batch is not None else self._dense_knn(x)
        else:
            graph = self.graph(x, edge_index, batch, edge_weight=edge_weight, idx=idx, mask=mask)
        return self.propagate(x, graph)

    @V.eager_only
    def _knn_edges(self, x: Tensor, batch: Tensor) -> EdgeList:
        """The ragged batch's kNN graph (the search: eager, one graph break when compiled)."""
        with V.trusted():
            e = knn_graph(
                x.detach(), self._k(), self._batch(x, batch), True, manifold=self.manifold
            )
        return EdgeList(e[0], e[1], x.shape[-2], None)

    @V.eager_only
    def _dense_knn(self, x: Tensor) -> DenseNeighbourhoods:
        """The dense kNN graph of each cloud (the search: eager, one graph break compiled)."""
        with V.trusted():
            return DenseNeighbourhoods(self.neighbours(x), None)

    def graph(
        self,
        x: Tensor,
        edge_index: Tensor | None = None,
        batch: Tensor | None = None,
        *,
        edge_weight: Tensor | None = None,
        idx: Tensor | None = None,
        mask: Tensor | None = None,
    ) -> Graph:
        """The neighbourhoods this layer aggregates over for points ``x`` (checked by the
        caller): the given ``edge_index`` (with its self loops and weights), the kNN graph
        within each graph of ``batch``, the given neighbour lists ``idx`` / ``mask``, the mesh
        of ``faces``, or the dense kNN graph of each cloud (a cloud of ``N < k`` points gives
        each point all ``N``, as PyG); the searches run on detached points (one graph break
        each when compiled)."""
        with V.trusted():
            if edge_index is not None:
                return self._given_edges(x, edge_index, edge_weight)
            if batch is not None:
                return self._knn_edges(x, batch)
            if idx is not None:
                idx, mask = self._check_idx(x, idx, mask)
            elif self.graph_idx is not None:
                if self.graph_idx.shape[0] != x.shape[-2]:
                    raise ValueError(
                        f"x must have N = {self.graph_idx.shape[0]} points (the mesh given as "
                        f"faces), got shape {tuple(x.shape)}"
                    )
                idx, mask = self.graph_idx, self.graph_mask
            else:
                idx = self.neighbours(x)
            if mask is not None and not isinstance(mask, Tensor):
                raise ValueError(f"mask must be a bool tensor, got {type(mask).__name__}")
            return DenseNeighbourhoods(idx, None if mask is None else mask.to(x.dtype))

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
        check_device(idx, x.device, "idx")
        if mask is not None:
            check_device(mask, x.device, "mask")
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

    def _given_edges(self, x: Tensor, edge_index: Tensor, edge_weight: Tensor | None) -> EdgeList:
        """The validated edge list with its weights and, if asked for, every node's self loop
        (:func:`~hypergeo.nn.gcn_edges`, no normalisation: the midpoint is scale-free); from
        the cache with ``cached=True``."""
        if self.cached:
            build = lambda: self._prepare_edges(x, edge_index, edge_weight)  # noqa: E731
            return self._graph_cache.get(edge_index, edge_weight, context_of(x), build)
        return self._prepare_edges(x, edge_index, edge_weight)

    def _prepare_edges(self, x: Tensor, edge_index: Tensor, edge_weight: Tensor | None) -> EdgeList:
        N = x.shape[-2]
        e = check_edge_index(edge_index, N, device=x.device)
        if edge_weight is not None:
            _check_weights(edge_weight, e.shape[1], x)
        if not self.add_self_loops and edge_weight is None:
            return EdgeList(e[0], e[1], N, None)
        e, w = gcn_edges(
            e, N, edge_weight, add_self_loops=self.add_self_loops, normalize=None, dtype=x.dtype
        )
        return EdgeList(e[0], e[1], N, w)

    def _batch(self, x: Tensor, batch: Tensor) -> Tensor:
        if x.dim() != 2:
            raise ValueError(
                f"x must have shape (P, {self.manifold.ambient_dim(self.in_channels)}) (flat "
                "points of all graphs) with batch, "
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
        check_device(point_mask, x.device, "point_mask")
        # the real points as a flat ragged batch, convolved, and put back (padding: origin)
        lead = point_mask.shape[:-1]
        cloud = torch.arange(math.prod(lead), device=x.device).view(lead)
        cloud = cloud.unsqueeze(-1).expand(point_mask.shape)[point_mask]
        real = check_on(self.manifold, x[point_mask], "x")
        with V.trusted():
            e = knn_graph(real.detach(), self._k(), cloud, True, manifold=self.manifold)
            out = self.propagate(real, EdgeList(e[0], e[1], real.shape[-2], None))
        pad = self.manifold_out.origin(
            *x.shape[:-1], out.shape[-1], dtype=out.dtype, device=out.device
        )
        return pad.detach().index_put((point_mask,), out)

    def __repr__(self) -> str:
        graph = "mesh" if self.graph_idx is not None else "dynamic"
        out = "" if self.manifold_out is self.manifold else f", manifold_out={self.manifold_out!r}"
        return (
            f"{type(self).__name__}({self.in_channels}, {self.out_channels}, k={self.k}, "
            f"manifold={self.manifold!r}{out}, act={self.act.act!r}, graph={graph}"
            + (", cached=True)" if self.cached else ")")
        )
