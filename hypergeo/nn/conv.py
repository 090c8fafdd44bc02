r"""``HGCNConv``: the hyperbolic graph convolution of HGCN over a given graph, in PyG's shape.

The core every graph convolution of :mod:`hypergeo.nn` shares (the dynamic :class:`DHGC` is
"build the kNN graph, then convolve" with it): a linear map on the manifold, an aggregation
of each target's messages over a neighbourhood layout
(:mod:`hypergeo.graph.neighbourhoods`), and the activation in the tangent space at the
origin, each asked of the manifold's hooks.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Literal

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..graph.batch import check_edge_index
from ..graph.neighbourhoods import DenseNeighbourhoods, EdgeList
from ..manifolds import Manifold
from ..manifolds import validation as V
from ..manifolds.precision import float32_math
from ._checks import check_features, check_manifold, check_on, check_positive_int
from ._graph_cache import GraphCache, context_of
from ._precision import as_float32, check_inputs
from .activation import HypAct
from .linear import MobiusLinear

__all__ = ["HGCNConv", "gcn_edges"]

Aggr = Literal["tangent", "attention", "midpoint"]
Norm = Literal["mean", "sym"] | None
_AGGRS = ("tangent", "attention", "midpoint")
_NORMS = ("mean", "sym", None)
Graph = DenseNeighbourhoods | EdgeList


def _check_weights(edge_weight: object, num_edges: int, like: Tensor) -> Tensor:
    if not isinstance(edge_weight, Tensor) or edge_weight.shape != (num_edges,):
        got = (
            tuple(edge_weight.shape)
            if isinstance(edge_weight, Tensor)
            else type(edge_weight).__name__
        )
        raise ValueError(f"edge_weight must have shape (E,) = ({num_edges},), got {got}")
    if not edge_weight.is_floating_point():
        raise ValueError(f"edge_weight must be a floating-point tensor, got {edge_weight.dtype}")
    if edge_weight.device != like.device:
        raise ValueError(
            f"edge_weight must be on the device of x, {like.device}, got {edge_weight.device}"
        )
    V.check_weights(edge_weight, "edge_weight")
    return edge_weight


def gcn_edges(
    edge_index: Tensor,
    num_nodes: int,
    edge_weight: Tensor | None = None,
    *,
    add_self_loops: bool = True,
    normalize: Norm = "mean",
    dtype: torch.dtype = torch.float32,
) -> tuple[Tensor, Tensor]:
    r"""The weighted edges a convolution aggregates over: ``(edge_index (2, E'), w (E',))``.

    Self loops (``add_self_loops``): every node gets one loop, of the weight its given loop
    had (the largest, if it was given several) or ``1`` (PyG's
    ``add_remaining_self_loops(fill_value=1)``); the given loops stay in the list with weight
    0, so the shapes do not depend on the data (compilable). Then the normalisation with
    ``deg_i = sum_{j -> i} w_ij``: ``"mean"`` ``w_ij / deg_i`` (HGCN's row-normalised
    adjacency ``D^-1 (A + I)``), ``"sym"`` ``w_ij / sqrt(deg_i deg_j)`` (GCN's ``D^-1/2 (A +
    I) D^-1/2``, degrees at the targets as PyG's ``gcn_norm``), ``None`` unchanged. A node
    without incoming weight keeps weight 0 on its edges (no division by zero).
    """
    if normalize not in _NORMS:
        raise ValueError(f"normalize must be one of {_NORMS}, got {normalize!r}")
    src, dst = edge_index[0], edge_index[1]
    device = edge_index.device
    w = (
        torch.ones(src.shape[0], dtype=dtype, device=device)
        if edge_weight is None
        else edge_weight.to(dtype)
    )
    if add_self_loops:
        loop = src == dst
        given = torch.full((num_nodes,), -math.inf, dtype=dtype, device=device)
        given = given.scatter_reduce(0, dst, torch.where(loop, w, -math.inf), "amax")
        loop_w = torch.where(torch.isinf(given), torch.ones_like(given), given)
        nodes = torch.arange(num_nodes, device=device)
        edge_index = torch.cat([edge_index, nodes.expand(2, num_nodes)], dim=1)
        w = torch.cat([torch.where(loop, torch.zeros_like(w), w), loop_w])
        src, dst = edge_index[0], edge_index[1]
    if normalize is None:
        return edge_index, w
    deg = torch.zeros(num_nodes, dtype=dtype, device=device).index_add_(0, dst, w)
    inv = torch.where(deg > 0, 1.0 / deg.clamp_min(torch.finfo(dtype).tiny), 0.0)
    if normalize == "mean":
        return edge_index, w * inv[dst]
    r = inv.sqrt()
    return edge_index, r[src] * w * r[dst]


class HGCNConv(nn.Module):
    r"""Hyperbolic graph convolution (Chami et al., *Hyperbolic Graph Convolutional Neural
    Networks*, NeurIPS 2019) over a given graph, in PyTorch Geometric's shape.

    .. math::
        h_j = W \otimes x_j \oplus b, \qquad
        m_i = \operatorname{AGG}_{j \in \mathcal N(i)}\big(w_{ij}, h_j\big), \qquad
        x_i' = \sigma^{\otimes}(m_i) = \exp_0^{c'}\big(\sigma(\log_0^{c} m_i)\big),

    with the aggregation ``aggr``:

    - ``"tangent"`` (HGCN's): ``m_i = exp_0(sum_j w_ij log_0 h_j)`` — the weighted sum of the
      messages in the tangent space at the origin (with ``normalize="mean"`` their weighted
      mean, HGCN's ``D^-1 (A + I)``);
    - ``"attention"`` (HGCN's ``use_att``, HGAT, GAT in the tangent space): ``m_i = exp_0(sum_j
      alpha_ij log_0 h_j)``, ``alpha_ij = w_ij exp(e_ij) / sum_l w_il exp(e_il)``,
      ``e_ij = LeakyReLU(a_dst . log_0 h_i + a_src . log_0 h_j)`` (GAT's ``a^T [W h_i || W
      h_j]``): the weights of each target sum to one, edge weights act as a prior;
    - ``"midpoint"`` (DHGC's): the weighted Einstein midpoint of the messages (the Lorentzian
      centroid on the hyperboloid), ``manifold.neighbourhood_midpoint``.

    ``w_ij`` are the edge weights after self loops and the normalisation (:func:`gcn_edges`).
    Messages flow from ``edge_index[0]`` (source ``j``) to ``edge_index[1]`` (target ``i``),
    PyG's ``flow="source_to_target"``; memory is ``O(E)`` (no dense adjacency; PyG is not
    imported). With ``manifold=Euclidean()`` it is the flat twin: ``"tangent"`` is GCN
    (``normalize="sym"``, ``bias=False``: exactly PyG's ``GCNConv(bias=False)``),
    ``"attention"`` a one-head GAT, ``"midpoint"`` a weighted mean. On the hyperboloid
    (:class:`~hypergeo.Lorentz`, points ``(..., D+1)``) every step is the same map read in the
    other model. Dropout is HGCN's: on the linear map's weight (DropConnect), and, for
    attention, on the attention weights; inactive in ``eval()``.

    Args:
        in_channels: dimension ``D_in`` of the input points (``D_in + 1`` coordinates on the
            hyperboloid).
        out_channels: dimension ``D_out`` of the output points.
        manifold: the input points' manifold (``PoincareBall(c)``, ``Lorentz(c)``,
            ``SphereProjection(c)``, ``Euclidean()``; ``c`` may be learnable).
        manifold_out: the output points' manifold (another curvature, as HGCN's per-layer
            ``c``). Default ``manifold``.
        act: the non-linearity in the tangent space (a module or callable); ``None`` is the
            identity. Default ``nn.ReLU()`` (HGCN's).
        aggr: ``"tangent"``, ``"attention"`` or ``"midpoint"``. Default ``"tangent"``.
        dropout: DropConnect probability on the weight. Default ``0``.
        attention_dropout: dropout on the attention weights (``aggr="attention"``).
            Default ``0``.
        bias: learn the Möbius bias. Default ``True``.
        add_self_loops: add each node's self loop where it has none (a given loop's weight is
            kept). Default ``True``.
        normalize: ``"mean"`` (HGCN), ``"sym"`` (GCN) or ``None``. Default ``"mean"``.
        negative_slope: of the attention's LeakyReLU. Default ``0.2`` (GAT's).
        flow: ``"source_to_target"`` (default) or ``"target_to_source"``, as PyG.
        cached: keep the prepared graph (checks, self loops, normalisation, the sort by
            target) and reuse it while the layer is called with the same, unmodified
            ``edge_index`` / ``edge_weight`` tensors, as PyG's ``GCNConv(cached=True)``
            (transductive training on one graph; :mod:`hypergeo.nn._graph_cache`). Default
            ``False``.

    Shapes:
        ``x: (..., N, D_in)`` points (leading axes share the graph; PyG: ``(N, D_in)``),
        ``edge_index: (2, E)`` int64, ``edge_weight: (E,)`` non-negative or ``None``
        ``-> (..., N, D_out)`` points of ``manifold_out``.

    Example:
        >>> import torch, hypergeo
        >>> H = hypergeo.Lorentz()
        >>> conv = hypergeo.nn.HGCNConv(4, 8, H, aggr="attention")
        >>> x = H.expmap0_features(0.5 * torch.randn(5, 4))  # 5 nodes, (5, 5)
        >>> edge_index = torch.tensor([[0, 1, 1, 2, 3], [1, 0, 2, 1, 4]])
        >>> conv(x, edge_index, torch.rand(5)).shape
        torch.Size([5, 9])
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        manifold: Manifold,
        *,
        manifold_out: Manifold | None = None,
        act: nn.Module | Callable[[Tensor], Tensor] | str | None = "relu",
        aggr: Aggr = "tangent",
        dropout: float = 0.0,
        attention_dropout: float = 0.0,
        bias: bool = True,
        add_self_loops: bool = True,
        normalize: Norm = "mean",
        negative_slope: float = 0.2,
        flow: Literal["source_to_target", "target_to_source"] = "source_to_target",
        cached: bool = False,
    ) -> None:
        super().__init__()
        self.cached = bool(cached)
        self._graph_cache = GraphCache()
        self.in_channels = check_positive_int(in_channels, "in_channels")
        self.out_channels = check_positive_int(out_channels, "out_channels")
        self.manifold = check_manifold(manifold)
        if aggr not in _AGGRS:
            raise ValueError(f"aggr must be one of {_AGGRS}, got {aggr!r}")
        if normalize not in _NORMS:
            raise ValueError(f"normalize must be one of {_NORMS}, got {normalize!r}")
        if flow not in ("source_to_target", "target_to_source"):
            raise ValueError(f"flow must be 'source_to_target' or 'target_to_source', got {flow!r}")
        for name, p in (("dropout", dropout), ("attention_dropout", attention_dropout)):
            if not (isinstance(p, int | float) and 0.0 <= p < 1.0):
                raise ValueError(f"{name} must be a probability in [0, 1), got {p!r}")
        self.aggr, self.normalize, self.flow = aggr, normalize, flow
        self.add_self_loops = bool(add_self_loops)
        self.dropout, self.attention_dropout = float(dropout), float(attention_dropout)
        self.negative_slope = float(negative_slope)
        self.linear = MobiusLinear(in_channels, out_channels, self.manifold, bias=bias)
        if act == "relu":
            act = nn.ReLU()
        self.act = HypAct(nn.Identity() if act is None else act, self.manifold, manifold_out)
        self.manifold_out = self.act.manifold_out
        if aggr == "attention":
            self.att_src = nn.Parameter(torch.empty(out_channels))
            self.att_dst = nn.Parameter(torch.empty(out_channels))
        else:
            self.register_parameter("att_src", None)
            self.register_parameter("att_dst", None)
        self._reset_attention()  # the linear map was initialised by its own constructor

    def reset_parameters(self) -> None:
        """The linear map as :class:`MobiusLinear`; the attention vectors Glorot-uniform; the
        cached graph (``cached=True``) forgotten."""
        self._graph_cache.clear()
        self.linear.reset_parameters()
        self._reset_attention()

    def _reset_attention(self) -> None:
        if self.att_src is not None:
            bound = math.sqrt(6.0 / (self.out_channels + 1))
            nn.init.uniform_(self.att_src, -bound, bound)
            nn.init.uniform_(self.att_dst, -bound, bound)

    # --- the core: transform, aggregate, update ----------------------------------------------

    def transform(self, x: Tensor) -> Tensor:
        """``h = W (x) x (+) b`` (the manifold's linear hook), the weight under DropConnect in
        training."""
        if not (self.training and self.dropout > 0):
            with V.trusted():
                return self.linear(x)  # the module itself: its hooks run
        W = F.dropout(self.linear.weight, self.dropout, training=True)
        with V.trusted():
            return self.manifold.linear(x, W, self.linear.bias)

    @float32_math
    def aggregate(self, h: Tensor, graph: Graph) -> Tensor:
        """``m_i = AGG_j (w_ij, h_j)`` over ``graph`` (weights in ``graph.w``)."""
        M = self.manifold
        with V.trusted():
            if self.aggr == "midpoint":
                return M.neighbourhood_midpoint(h, graph)
            u = M.logmap0_features(h)
            if self.aggr == "attention":
                graph = graph.reweighted(self._attention(u, graph))
            w = None if graph.w is None else graph.w.to(u.dtype)
            return M.expmap0_features(graph.sum(u, w))

    def update(self, m: Tensor) -> Tensor:
        """``x' = exp_0^out(act(log_0 m))``."""
        with V.trusted():
            return self.act(m)

    def propagate(self, x: Tensor, graph: Graph) -> Tensor:
        """The convolution of checked points ``x`` over ``graph``: transform, aggregate,
        update."""
        return self.update(self.aggregate(self.transform(x), graph))

    def _attention(self, u: Tensor, graph: Graph) -> Tensor:
        """``alpha_ij`` per entry of ``graph``: the weighted softmax over each target's
        incoming entries of ``LeakyReLU(a_dst . u_i + a_src . u_j)``."""
        s_src = (u @ self.att_src.to(u.dtype)).unsqueeze(-1)  # (..., M, 1)
        s_dst = (u @ self.att_dst.to(u.dtype)).unsqueeze(-1)
        e = F.leaky_relu(graph.gather(s_src) + graph.spread(s_dst), self.negative_slope)
        e = e - graph.spread(graph.reduce_max(e)).detach()  # per-target shift (exact softmax)
        p = e.exp()
        if graph.w is not None:
            p = p * graph.edge_weights(graph.w.to(u.dtype))
        den = graph.spread(graph.reduce(p))
        alpha = (p / den.clamp_min(torch.finfo(u.dtype).tiny)).squeeze(-1)
        if self.training and self.attention_dropout > 0:
            alpha = F.dropout(alpha, self.attention_dropout, training=True)
        return alpha

    # --- PyG's forward ---------------------------------------------------------------------

    def forward(self, x: Tensor, edge_index: Tensor, edge_weight: Tensor | None = None) -> Tensor:
        """Convolve points ``x: (..., N, in)`` over ``edge_index: (2, E)`` with optional
        ``edge_weight: (E,)``; ``-> (..., N, out)`` points of ``manifold_out``."""
        half = check_inputs(self.linear.weight, ("x", x))
        if half is not None:
            return as_float32(self, half, x, edge_index, edge_weight)
        check_features(x, "x", self.manifold.ambient_dim(self.in_channels), min_ndim=2)
        if self.cached:
            build = lambda: self._edges(x, edge_index, edge_weight)  # noqa: E731
            graph = self._graph_cache.get(edge_index, edge_weight, context_of(x), build)
        else:
            graph = self._edges(x, edge_index, edge_weight)
        check_on(self.manifold, x, "x")
        return self.propagate(x, graph)

    def _edges(self, x: Tensor, edge_index: Tensor, edge_weight: Tensor | None) -> EdgeList:
        """The checked edge list of this call with its self loops and normalised weights."""
        N = x.shape[-2]
        e = check_edge_index(edge_index, N)
        if e.device != x.device:
            raise ValueError(f"edge_index must be on the device of x, {x.device}, got {e.device}")
        if self.flow == "target_to_source":
            e = e.flip(0)
        if edge_weight is not None:
            _check_weights(edge_weight, e.shape[1], x)
        e, w = gcn_edges(
            e,
            N,
            edge_weight,
            add_self_loops=self.add_self_loops,
            normalize=self.normalize,
            dtype=x.dtype,
        )
        return EdgeList(e[0], e[1], N, w)

    def extra_repr(self) -> str:
        out = "" if self.manifold_out is self.manifold else f", manifold_out={self.manifold_out!r}"
        return (
            f"{self.in_channels}, {self.out_channels}, manifold={self.manifold!r}{out}, "
            f"aggr={self.aggr!r}, normalize={self.normalize!r}, dropout={self.dropout}"
            + (", cached=True" if self.cached else "")
        )
