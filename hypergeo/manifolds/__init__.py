"""Manifolds: the functional cores (Poincaré ball, hyperboloid) and the manifold objects
layers take (the Riemannian core :class:`Manifold`, the ball's :class:`GyrovectorSpace` mixin)."""

from . import lorentz, poincare
from .ball import PoincareBall
from .base import GyrovectorSpace, HyperbolicManifold, Manifold
from .euclidean import Euclidean
from .hyperboloid import Lorentz

__all__ = [
    "Euclidean",
    "GyrovectorSpace",
    "HyperbolicManifold",
    "Lorentz",
    "Manifold",
    "PoincareBall",
    "lorentz",
    "poincare",
]
