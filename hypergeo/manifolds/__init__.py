"""Manifolds: the functional Poincaré-ball core and the manifold objects layers take."""

from . import poincare
from .ball import PoincareBall
from .base import Manifold
from .euclidean import Euclidean

__all__ = ["Euclidean", "Manifold", "PoincareBall", "poincare"]
