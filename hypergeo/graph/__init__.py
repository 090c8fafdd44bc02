"""Neighbour search on manifolds: exact geodesic kNN, feature gathering, PyG interop, and
Gromov's delta (how tree-like a graph or point set is)."""

from .batch import (
    add_remaining_self_loops,
    edge_index_to_neighbours,
    from_dense_batch,
    neighbours_to_edge_index,
    to_dense_batch,
)
from .delta import GromovDelta, gromov_delta, shortest_path_lengths
from .edge_index import knn_graph
from .gather import knn_gather
from .knn import KNN, knn, knn_indices

__all__ = [
    "KNN",
    "GromovDelta",
    "add_remaining_self_loops",
    "edge_index_to_neighbours",
    "from_dense_batch",
    "gromov_delta",
    "knn",
    "knn_gather",
    "knn_graph",
    "knn_indices",
    "neighbours_to_edge_index",
    "shortest_path_lengths",
    "to_dense_batch",
]
