"""Neighbour search on manifolds: exact geodesic kNN, feature gathering, PyG interop."""

from .edge_index import knn_graph
from .gather import knn_gather
from .knn import KNN, knn, knn_indices

__all__ = ["KNN", "knn", "knn_gather", "knn_graph", "knn_indices"]
