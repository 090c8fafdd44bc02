"""Neighbour search on manifolds: exact geodesic kNN, feature gathering, PyG interop."""

from .batch import (
    add_remaining_self_loops,
    edge_index_to_neighbours,
    from_dense_batch,
    neighbours_to_edge_index,
    to_dense_batch,
)
from .edge_index import knn_graph
from .gather import knn_gather
from .knn import KNN, knn, knn_indices

__all__ = [
    "KNN",
    "add_remaining_self_loops",
    "edge_index_to_neighbours",
    "from_dense_batch",
    "knn",
    "knn_gather",
    "knn_graph",
    "knn_indices",
    "neighbours_to_edge_index",
    "to_dense_batch",
]
