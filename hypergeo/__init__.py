"""hypergeo: hyperbolic graph layers for PyTorch.

Poincaré-ball and hyperboloid operations (:mod:`hypergeo.poincare`, :mod:`hypergeo.lorentz`),
manifold objects (:class:`PoincareBall`, :class:`Lorentz`, :class:`Euclidean`) that every layer
takes as ``manifold=``, so that "hyperbolic vs Euclidean" is one argument.
"""

from . import graph, nn, optim
from .graph import KNN, knn, knn_gather, knn_graph, knn_indices
from .manifolds import Euclidean, Lorentz, Manifold, PoincareBall, lorentz, poincare
from .manifolds.validation import get_default_validate_args, set_default_validate_args

__version__ = "0.1.0"

__all__ = [
    "KNN",
    "Euclidean",
    "Lorentz",
    "Manifold",
    "PoincareBall",
    "__version__",
    "get_default_validate_args",
    "graph",
    "knn",
    "knn_gather",
    "knn_graph",
    "knn_indices",
    "lorentz",
    "nn",
    "optim",
    "poincare",
    "set_default_validate_args",
]
