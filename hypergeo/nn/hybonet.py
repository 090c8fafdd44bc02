r"""HyboNet (Chen et al., *Fully Hyperbolic Neural Networks*, ACL 2022): the fully hyperbolic
linear layer on the hyperboloid and its graph convolution.

A Lorentz transformation (boost and rotation) is linear in the hyperboloid's ambient
coordinates, so HyboNet learns a linear map of the ambient vector directly, with the time
coordinate of the output reparametrised (a sigmoid with a learnable scale) and the spatial
part rescaled onto the hyperboloid: no ``exp_0`` / ``log_0`` round trip through the tangent
space. There is no ball twin: the ball has no linear ambient structure for its isometries (they
are Möbius transformations), so the same layer on the ball would be this one read through the
isometry (``Lorentz.to_ball`` / ``from_ball``), which users compose themselves.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ..graph.batch import check_edge_index
from ..graph.neighbourhoods import EdgeList
from ..manifolds import Manifold
from ..manifolds import validation as V
from ._checks import check_features, check_manifold, check_on, check_positive_int
from ._graph_cache import GraphCache, context_of
from ._precision import as_float32, check_inputs
from .conv import Norm, _check_weights, gcn_edges

__all__ = ["LorentzConv", "LorentzLinear"]


class LorentzLinear(nn.Module):
    r"""HyboNet's fully hyperbolic linear layer on the hyperboloid of curvature ``-c``.

    .. math::
        y = M \,\sigma(x), \qquad
        t = \tfrac{1}{\sqrt c}\big(\operatorname{sigmoid}(y_0)\, e^{s} + 1.1\big), \qquad
        x'_{1:} = \sqrt{t^2 - 1/c}\; \frac{y_{1:}}{|y_{1:}|}, \qquad
        x'_0 = \sqrt{1/c + |x'_{1:}|^2},

    with ``M`` a learnable ``(D_out + 1) x (D_in + 1)`` matrix (``nn.Linear`` with bias) on the
    ambient coordinates, ``sigma`` an optional non-linearity applied to them first (HyboNet
    applies the previous layer's activation there), dropout on ``sigma(x)``, and ``s`` the
    learnable log-scale of the time coordinate (HyboNet's ``scale``, initialised to
    ``log 10``). Chen et al. write it for ``c = 1``; the ``1/sqrt(c)`` factors are the same
    layer on the hyperboloid of radius ``1/sqrt(c)``. The output's time coordinate is
    recomputed from its spatial part (hypergeo's convention), so the output lies on the
    hyperboloid even where ``y_1:`` vanishes (there the direction is ``e_1``).

    Args:
        in_channels: dimension ``D_in`` of the input points (``D_in + 1`` coordinates).
        out_channels: dimension ``D_out`` of the output points.
        manifold: a hyperboloid (:class:`~hypergeo.Lorentz`, ``c`` may be learnable): a model
            whose :meth:`~hypergeo.Manifold.point_from_spatial` hook puts a spatial part on it.
        bias: the affine term of ``M``. Default ``True``.
        dropout: dropout on the ambient input. Default ``0``.
        scale: the initial time scale ``e^s``. Default ``10`` (HyboNet's).
        learn_scale: learn ``s``. Default ``True``.
        act: the non-linearity ``sigma`` on the ambient input (``None``: none). Default
            ``None``.

    Shapes:
        ``x: (..., D_in + 1) -> (..., D_out + 1)`` points.

    Example:
        >>> import torch, hypergeo
        >>> H = hypergeo.Lorentz()
        >>> lin = hypergeo.nn.LorentzLinear(4, 8, H)
        >>> y = lin(H.expmap0_features(torch.randn(3, 4)))
        >>> y.shape, bool(H.check_point(y) is y)
        (torch.Size([3, 9]), True)
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        manifold: Manifold,
        *,
        bias: bool = True,
        dropout: float = 0.0,
        scale: float = 10.0,
        learn_scale: bool = True,
        act: nn.Module | Callable[[Tensor], Tensor] | None = None,
    ) -> None:
        super().__init__()
        self.in_channels = check_positive_int(in_channels, "in_channels")
        self.out_channels = check_positive_int(out_channels, "out_channels")
        self.manifold = check_manifold(manifold)
        try:  # asked once: the layer needs a model whose points are time + spatial part
            with V.trusted():
                self.manifold.point_from_spatial(torch.zeros(1, out_channels))
        except NotImplementedError as err:
            raise ValueError(f"manifold cannot be used by LorentzLinear: {err}") from None
        if not (isinstance(dropout, int | float) and 0.0 <= dropout < 1.0):
            raise ValueError(f"dropout must be a probability in [0, 1), got {dropout!r}")
        if not (isinstance(scale, int | float) and math.isfinite(scale) and scale > 0):
            raise ValueError(f"scale must be a positive number, got {scale!r}")
        n_in = self.manifold.ambient_dim(in_channels)
        n_out = self.manifold.ambient_dim(out_channels)
        self.weight = nn.Linear(n_in, n_out, bias=bias)
        self.log_scale = nn.Parameter(torch.tensor(math.log(scale)), requires_grad=learn_scale)
        self.dropout = float(dropout)
        self.act = act
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """HyboNet's initialisation: ``M`` uniform in ``+-1/sqrt(D_out + 1)`` with the column
        of the input's time coordinate zero (the output does not start by reading ``x_0``),
        the bias zero."""
        bound = 1.0 / math.sqrt(self.weight.out_features)
        nn.init.uniform_(self.weight.weight, -bound, bound)
        with torch.no_grad():
            self.weight.weight[:, 0] = 0.0
        if self.weight.bias is not None:
            nn.init.zeros_(self.weight.bias)

    def forward(self, x: Tensor) -> Tensor:
        """Map points ``x: (..., in_channels + 1)`` to ``(..., out_channels + 1)``."""
        half = check_inputs(self.weight.weight, ("x", x))
        if half is not None:
            return as_float32(self, half, x)
        M = self.manifold
        check_features(x, "x", M.ambient_dim(self.in_channels), min_ndim=1, what="")
        check_on(M, x, "x")
        if self.act is not None:
            x = self.act(x)
        if self.training and self.dropout > 0:
            x = F.dropout(x, self.dropout, training=True)
        y = self.weight(x)
        y0, ys = y[..., :1], y[..., 1:]
        R = M.curvature(y).rsqrt()
        t = R * (torch.sigmoid(y0) * self.log_scale.exp().to(y.dtype) + 1.1)
        n = torch.linalg.vector_norm(ys, dim=-1, keepdim=True)
        tiny = math.sqrt(torch.finfo(y.dtype).tiny)
        e1 = torch.zeros_like(ys)
        e1[..., 0] = 1.0
        direction = torch.where(n > tiny, ys / n.clamp_min(tiny), e1)
        radius = torch.sqrt((t - R) * (t + R))  # t >= 1.1 R: no cancellation
        with V.trusted():
            return M.point_from_spatial(radius * direction)

    def extra_repr(self) -> str:
        return (
            f"{self.in_channels}, {self.out_channels}, manifold={self.manifold!r}, "
            f"bias={self.weight.bias is not None}, dropout={self.dropout}"
        )


class LorentzConv(nn.Module):
    r"""HyboNet's graph convolution (``LorentzGraphConvolution``): the fully hyperbolic
    linear layer, then the weighted Lorentzian centroid of each target's messages.

    .. math::
        h_j = \operatorname{LorentzLinear}(x_j), \qquad
        x_i' = \frac{\sum_j w_{ij} h_j}{\sqrt c\, \big|\|\sum_j w_{ij} h_j\|_L\big|}

    (:meth:`~hypergeo.Manifold.neighbourhood_midpoint` on the hyperboloid), over the weighted
    edges of :func:`~hypergeo.nn.gcn_edges` (self loops and HGCN's row normalisation by
    default; the centroid does not depend on the weights' scale per target). The
    non-linearity of HyboNet sits at the input of the linear layer (``act``).

    Args:
        in_channels, out_channels, manifold, bias, dropout, scale, act: as
            :class:`LorentzLinear`.
        add_self_loops: add each node's self loop where it has none. Default ``True``.
        normalize: ``"mean"``, ``"sym"`` or ``None`` (see :func:`~hypergeo.nn.gcn_edges`).
            Default ``"mean"``.
        cached: reuse the prepared graph (checks, self loops, normalised weights, the sort
            by target) while called with the same, unmodified ``edge_index`` /
            ``edge_weight`` tensors (:class:`HGCNConv`'s ``cached``, PyG's
            ``GCNConv(cached=True)``). Default ``False``.

    Shapes:
        ``x: (..., N, D_in + 1)``, ``edge_index: (2, E)``, ``edge_weight: (E,)`` or ``None``
        ``-> (..., N, D_out + 1)``.

    Example:
        >>> import torch, hypergeo
        >>> H = hypergeo.Lorentz()
        >>> conv = hypergeo.nn.LorentzConv(4, 8, H, act=torch.nn.ReLU())
        >>> x = H.expmap0_features(torch.randn(5, 4))
        >>> conv(x, torch.tensor([[0, 1, 2, 3], [1, 2, 3, 4]])).shape
        torch.Size([5, 9])
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        manifold: Manifold,
        *,
        bias: bool = True,
        dropout: float = 0.0,
        scale: float = 10.0,
        act: nn.Module | Callable[[Tensor], Tensor] | None = None,
        add_self_loops: bool = True,
        normalize: Norm = "mean",
        cached: bool = False,
    ) -> None:
        super().__init__()
        self.cached = bool(cached)
        self._graph_cache = GraphCache()
        self.linear = LorentzLinear(
            in_channels, out_channels, manifold, bias=bias, dropout=dropout, scale=scale, act=act
        )
        self.manifold = self.linear.manifold
        self.in_channels, self.out_channels = in_channels, out_channels
        self.add_self_loops, self.normalize = bool(add_self_loops), normalize
        gcn_edges(torch.zeros(2, 0, dtype=torch.long), 0, normalize=normalize)  # checks it

    def reset_parameters(self) -> None:
        """Re-initialise the linear layer; forget the cached graph (``cached=True``)."""
        self._graph_cache.clear()
        self.linear.reset_parameters()

    def forward(self, x: Tensor, edge_index: Tensor, edge_weight: Tensor | None = None) -> Tensor:
        """Convolve points ``x: (..., N, in + 1)`` over ``edge_index``."""
        half = check_inputs(self.linear.weight.weight, ("x", x))
        if half is not None:
            return as_float32(self, half, x, edge_index, edge_weight)
        check_features(x, "x", self.manifold.ambient_dim(self.in_channels), min_ndim=2)
        if self.cached:
            build = lambda: self._edges(x, edge_index, edge_weight)  # noqa: E731
            graph = self._graph_cache.get(edge_index, edge_weight, context_of(x), build)
        else:
            graph = self._edges(x, edge_index, edge_weight)
        h = self.linear(x)
        with V.trusted():
            return self.manifold.neighbourhood_midpoint(h, graph)

    def _edges(self, x: Tensor, edge_index: Tensor, edge_weight: Tensor | None) -> EdgeList:
        """The checked edge list of this call with its self loops and normalised weights."""
        N = x.shape[-2]
        e = check_edge_index(edge_index, N)
        if e.device != x.device:
            raise ValueError(f"edge_index must be on the device of x, {x.device}, got {e.device}")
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
