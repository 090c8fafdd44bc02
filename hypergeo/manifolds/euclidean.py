"""``Euclidean``: flat space under the Poincaré-ball method names."""

from __future__ import annotations

import torch
from torch import Tensor

from . import poincare as P
from . import validation as V
from .base import GyrovectorSpace, Manifold, _size
from .precision import float32_math
from .ranking import ConformalRanking


class Euclidean(Manifold, GyrovectorSpace):
    r"""Flat ``R^D`` with the method names of :class:`~hypergeo.PoincareBall`.

    ``mobius_add = +``, ``mobius_scalar_mul = *``, ``mobius_matvec = M x``,
    ``expmap_x(u) = x + u``, ``logmap_x(y) = y - x``, ``expmap0 = logmap0 = project =`` the
    identity, ``dist = |x - y|``, ``lambda_x = 1``, gyrations and transports are identities,
    and ``einstein_midpoint`` is the weighted mean. It is the ``c -> 0`` limit of the ball up
    to the factor 2 of the conformal metric, which the flat space does not carry. Passing
    ``manifold=Euclidean()`` to any layer gives its Euclidean counterpart (the paper's "EU").
    """

    is_flat = True

    def check_point(self, x: Tensor, name: str = "x") -> Tensor:
        """Raise ``ValueError`` naming ``name`` unless ``x: (..., D)`` is finite (every finite
        vector is a point of flat space); return ``x``. Runs even when checks are off."""
        P._check_point(x, name)
        V.check_finite(x, name, "points", force=True)
        return x

    def _neighbour_ranking(self, like: Tensor) -> ConformalRanking:
        """``t = |x - y|^2`` (:class:`~hypergeo.manifolds.ranking.ConformalRanking`, flat)."""
        return ConformalRanking(None)

    @float32_math
    def mobius_add(self, x: Tensor, y: Tensor) -> Tensor:
        """``x + y``; ``(..., D) -> (..., D)``."""
        P._check_pair(x, y, "x", "y")
        self._points((x, "x"), (y, "y"))
        return x + y

    @float32_math
    def mobius_scalar_mul(self, r: Tensor | float, x: Tensor) -> Tensor:
        """``r x``; ``r`` broadcastable to ``(..., 1)``."""
        P._check_point(x, "x")
        self._points((x, "x"))
        return r * x

    @float32_math
    def mobius_matvec(self, M: Tensor, x: Tensor) -> Tensor:
        """``M x``; ``M: (out, in)``, ``x: (..., in) -> (..., out)``."""
        P._check_point(x, "x")
        self._points((x, "x"))
        return P._linear(M, x)

    @float32_math
    def expmap(self, x: Tensor, u: Tensor) -> Tensor:
        """``x + u``."""
        P._check_pair(x, u, "x", "u")
        self._points((x, "x"), (u, "u"))
        return x + u

    @float32_math
    def logmap(self, x: Tensor, y: Tensor) -> Tensor:
        """``y - x``."""
        P._check_pair(x, y, "x", "y")
        self._points((x, "x"), (y, "y"))
        return y - x

    @float32_math
    def expmap0(self, u: Tensor) -> Tensor:
        """The identity."""
        P._check_point(u, "u")
        self._points((u, "u"))
        return u

    @float32_math
    def logmap0(self, y: Tensor) -> Tensor:
        """The identity."""
        P._check_point(y, "y")
        self._points((y, "y"))
        return y

    @float32_math
    def dist(self, x: Tensor, y: Tensor, keepdim: bool = False) -> Tensor:
        """``|x - y|``; ``(..., D) -> (...)``."""
        P._check_pair(x, y, "x", "y")
        self._points((x, "x"), (y, "y"))
        return torch.linalg.vector_norm(x - y, dim=-1, keepdim=keepdim)

    @float32_math
    def project(self, x: Tensor) -> Tensor:
        """The identity."""
        P._check_point(x, "x")
        self._points((x, "x"))
        return x

    @float32_math
    def lambda_x(self, x: Tensor, keepdim: bool = False) -> Tensor:
        """``1`` everywhere; ``(..., D) -> (...)``."""
        P._check_point(x, "x")
        self._points((x, "x"))
        return torch.ones_like(x[..., :1] if keepdim else x[..., 0])

    @float32_math
    def inner(self, x: Tensor, u: Tensor, v: Tensor, keepdim: bool = False) -> Tensor:
        """``<u, v>``."""
        P._check_pair(x, u, "x", "u")
        P._check_pair(x, v, "x", "v")
        self._points((x, "x"), (u, "u"), (v, "v"))
        return (u * v).sum(dim=-1, keepdim=keepdim)

    @float32_math
    def norm(self, x: Tensor, u: Tensor, keepdim: bool = False) -> Tensor:
        """``|u|``."""
        P._check_pair(x, u, "x", "u")
        self._points((x, "x"), (u, "u"))
        return torch.linalg.vector_norm(u, dim=-1, keepdim=keepdim)

    @float32_math
    def gyration(self, u: Tensor, v: Tensor, w: Tensor) -> Tensor:
        """``w`` (flat space has trivial gyrations)."""
        P._check_pair(u, v, "u", "v")
        P._check_pair(u, w, "u", "w")
        self._points((u, "u"), (v, "v"), (w, "w"))
        return w.expand(torch.broadcast_shapes(u.shape, v.shape, w.shape))

    @float32_math
    def transp(self, x: Tensor, y: Tensor, v: Tensor) -> Tensor:
        """``v`` (the identity)."""
        P._check_pair(x, y, "x", "y")
        P._check_pair(x, v, "x", "v")
        self._points((x, "x"), (y, "y"), (v, "v"))
        return v.expand(torch.broadcast_shapes(x.shape, y.shape, v.shape))

    @float32_math
    def transp0(self, y: Tensor, u: Tensor) -> Tensor:
        """``u`` (the identity)."""
        P._check_pair(y, u, "y", "u")
        self._points((y, "y"), (u, "u"))
        return u.expand(torch.broadcast_shapes(y.shape, u.shape))

    @float32_math
    def egrad2rgrad(self, x: Tensor, g: Tensor) -> Tensor:
        """``g`` (the identity)."""
        P._check_pair(x, g, "x", "g")
        self._points((x, "x"), (g, "g"))
        return g

    @float32_math
    def einstein_midpoint(
        self, x: Tensor, weights: Tensor | None = None, *, dim: int = -2, keepdim: bool = False
    ) -> Tensor:
        """Weighted mean ``sum w_i x_i / sum w_i`` over ``dim``; ``(..., N, D) -> (..., D)``."""
        dim = P._check_midpoint(x, weights, dim)
        self._points((x, "x"))
        if weights is not None:
            V.check_weights(weights)
        if weights is None:
            return x.mean(dim=dim, keepdim=keepdim)
        w = weights.unsqueeze(-1)
        num = (w * x).sum(dim=dim, keepdim=keepdim)
        den = w.sum(dim=dim, keepdim=keepdim)
        tiny = torch.finfo(x.dtype).tiny
        den = torch.where(den.abs() < tiny, torch.full_like(den, tiny), den)
        return num / den

    @float32_math
    def poincare_to_klein(self, x: Tensor) -> Tensor:
        """The identity."""
        P._check_point(x, "x")
        self._points((x, "x"))
        return x

    @float32_math
    def klein_to_poincare(self, k: Tensor) -> Tensor:
        """The identity."""
        P._check_point(k, "k")
        self._points((k, "k"))
        return k

    def extra_repr(self) -> str:
        return ""

    @float32_math
    def cdist(self, x: Tensor, y: Tensor) -> Tensor:
        """``D_ij = |x_i - y_j|``; ``(..., N, D), (..., M, D) -> (..., N, M)``.

        One matrix product with the close pairs recomputed from direct differences (as
        :func:`hypergeo.poincare.cdist`), so there is no cancellation and the gradient at
        coincident points is zero, where ``torch.cdist``'s matrix-product path is not exact.
        """
        P._check_point_sets(x, y, "x", "y")
        self._points((x, "x"), (y, "y"))
        return P._pairwise_diff_norm(x, y)

    @float32_math
    def proju(self, x: Tensor, v: Tensor) -> Tensor:
        """The identity (every vector is tangent); ``(..., D)``."""
        P._check_pair(x, v, "x", "v")
        self._points((x, "x"), (v, "v"))
        return v.expand(torch.broadcast_shapes(x.shape, v.shape))

    def origin(
        self, *size: int, dtype: torch.dtype | None = None, device: torch.device | None = None
    ) -> Tensor:
        """Zeros of shape ``size = (..., D)``."""
        return torch.zeros(_size(size), dtype=dtype, device=device)

    @float32_math
    def dist0(self, x: Tensor, keepdim: bool = False) -> Tensor:
        """``|x|``; ``(..., D) -> (...)``."""
        P._check_point(x, "x")
        self._points((x, "x"))
        return torch.linalg.vector_norm(x, dim=-1, keepdim=keepdim)

    @float32_math
    def transp0back(self, x: Tensor, u: Tensor) -> Tensor:
        """``u`` (the identity)."""
        P._check_pair(x, u, "x", "u")
        self._points((x, "x"), (u, "u"))
        return u.expand(torch.broadcast_shapes(x.shape, u.shape))
