"""hypergeo: hyperbolic graph layers for PyTorch.

Poincaré-ball operations (:mod:`hypergeo.poincare`), manifold objects
(:class:`PoincareBall`, :class:`Euclidean`) that every layer takes as ``manifold=``, so that
"hyperbolic vs Euclidean" is one argument.
"""

from . import graph, nn, optim
from .graph import KNN, knn, knn_gather, knn_graph, knn_indices
from .manifolds import Euclidean, Manifold, PoincareBall, poincare
from .manifolds.validation import get_default_validate_args, set_default_validate_args

__version__ = "0.1.0"

__all__ = [
    "KNN",
    "Euclidean",
    "Manifold",
    "PoincareBall",
    "__version__",
    "get_default_validate_args",
    "graph",
    "knn",
    "knn_gather",
    "knn_graph",
    "knn_indices",
    "nn",
    "optim",
    "poincare",
    "set_default_validate_args",
]
