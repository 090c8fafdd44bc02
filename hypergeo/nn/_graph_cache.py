"""The prepared-graph cache of the given-graph convolutions (``cached=True``, as PyG's
``GCNConv``).

Preparing a given ``edge_index`` costs passes over the edges on every call: the range checks,
the self loops and the normalisation (:func:`~hypergeo.nn.gcn_edges`), and at the first sum
the edge list's sort by target and its CSR rows (:meth:`~hypergeo.graph.neighbourhoods.
EdgeList.csr`). A layer built with ``cached=True`` keeps the prepared :class:`EdgeList` and
reuses it while it is called with the same graph: the same ``edge_index`` (and
``edge_weight``) tensor objects, unmodified (their ``_version`` counters, bumped by every
in-place write), with the same number of nodes, feature dtype and device. A learned
``edge_weight`` (one that requires grad) is never cached: its graph belongs to one backward.
Any other graph is prepared afresh and replaces the entry. The cache holds the key tensors
and the prepared graph (``O(E)`` memory) until the next miss or :meth:`GraphCache.clear`; it
is skipped while compiling (no host-side key there).
"""

from __future__ import annotations

from collections.abc import Callable

from torch import Tensor

from ..graph.neighbourhoods import EdgeList
from ..manifolds import validation as V

__all__ = ["GraphCache", "context_of"]


def _tag(t: Tensor | None) -> tuple[object, ...] | None:
    return None if t is None else (t._version, t.data_ptr(), tuple(t.shape), t.dtype)


class GraphCache:
    """One prepared graph, reused while the key tensors and the call's context match."""

    def __init__(self) -> None:
        self._tensors: tuple[Tensor | None, ...] = ()
        self._key: tuple[object, ...] | None = None
        self._graph: EdgeList | None = None

    def clear(self) -> None:
        """Forget the prepared graph (and release the key tensors)."""
        self._tensors, self._key, self._graph = (), None, None

    def get(
        self,
        edge_index: Tensor,
        edge_weight: Tensor | None,
        context: tuple[object, ...],
        build: Callable[[], EdgeList],
    ) -> EdgeList:
        """The cached graph for this call, else ``build()`` (stored, with its CSR order)."""
        if not V.eager() or (edge_weight is not None and edge_weight.requires_grad):
            return build()  # compiling, or learned weights: their graph is rebuilt per call
        key = (_tag(edge_index), _tag(edge_weight), *context)
        same = len(self._tensors) == 2 and all(
            a is b for a, b in zip(self._tensors, (edge_index, edge_weight), strict=True)
        )
        if same and self._key == key and self._graph is not None:
            return self._graph
        graph = build()
        if graph.src.device.type == "cpu" and graph.dst.numel():
            graph.csr()  # the sort by target, kept with the graph
        self._tensors, self._key, self._graph = (edge_index, edge_weight), key, graph
        return graph


def context_of(x: Tensor, *extra: object) -> tuple[object, ...]:
    """The parts of a call besides the graph tensors that the prepared graph depends on."""
    return (x.shape[-2], x.dtype, x.device, *extra)
