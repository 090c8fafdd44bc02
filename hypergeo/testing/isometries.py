"""Isometries of the models, computed by the kit itself in float64.

An :class:`Isometry` maps points ``(..., A)`` to points ``(..., A)`` of the same model and
keeps geodesic distances. The kit applies it in float64 and rounds the result to the input's
dtype, so the map never depends on the implementation under test. The constructors here are
the model's own formulas:

- Poincaré ball of curvature ``-c``: Möbius translations ``x -> a (+)_c x`` and orthogonal
  maps ``x -> Q x``;
- Euclidean space: translations ``x -> x + b`` and orthogonal maps;
- hyperboloid ``-x0^2 + |x_1:|^2 = -1/c`` (time coordinate first): Lorentz boosts and
  rotations of the space coordinates.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

__all__ = [
    "Isometry",
    "as_isometry",
    "boost_from_origin",
    "euclidean_translation",
    "lorentz_boost",
    "lorentz_rotation",
    "mobius_add64",
    "mobius_translation",
    "orthogonal",
    "random_orthogonal",
    "random_unit",
]


@dataclass(frozen=True)
class Isometry:
    """A distance-preserving map of a model, ``(..., A) -> (..., A)``.

    Args:
        kind: the family, as layers name it when they claim equivariance (``"orthogonal"``,
            ``"translation"``, ``"boost"`` or a name of your own).
        fn: the map on float64 points.
        description: what it is, for failure reports.

    Calling it on a tensor evaluates ``fn`` in float64 and rounds back to the input's dtype.
    """

    kind: str
    fn: Callable[[Tensor], Tensor]
    description: str = ""

    def __call__(self, x: Tensor) -> Tensor:
        return self.fn(x.detach().to(torch.float64)).to(dtype=x.dtype, device=x.device)

    def __repr__(self) -> str:
        return f"Isometry({self.kind}: {self.description})" if self.description else self.kind


def as_isometry(obj: Isometry | Callable[[Tensor], Tensor]) -> Isometry:
    """Wrap a plain callable as an :class:`Isometry` (its kind is the callable's name)."""
    if isinstance(obj, Isometry):
        return obj
    if not callable(obj):
        raise ValueError(f"isometries must be Isometry objects or callables, got {obj!r}")
    name = getattr(obj, "__name__", type(obj).__name__)
    return Isometry(kind=name, fn=obj, description=name)


def random_unit(dim: int, generator: torch.Generator) -> Tensor:
    """A uniformly random unit vector of ``R^dim`` (float64)."""
    v = torch.randn(dim, generator=generator, dtype=torch.float64)
    n = torch.linalg.vector_norm(v)
    return v / n if float(n) > 1e-12 else torch.eye(dim, dtype=torch.float64)[0]


def random_orthogonal(dim: int, generator: torch.Generator) -> Tensor:
    """A Haar-random orthogonal ``(dim, dim)`` matrix (float64; reflections included)."""
    a = torch.randn(dim, dim, generator=generator, dtype=torch.float64)
    q, r = torch.linalg.qr(a)
    return q * torch.sign(torch.diagonal(r)).where(torch.diagonal(r) != 0, torch.ones(dim))


def orthogonal(Q: Tensor, *, offset: int = 0) -> Isometry:
    """``x -> Q x`` on the coordinates ``offset:`` (``offset=1`` skips a time coordinate)."""
    Q = Q.detach().to(torch.float64)

    def fn(x: Tensor) -> Tensor:
        q = Q.to(x.device)
        head, tail = x[..., :offset], x[..., offset:]
        return torch.cat([head, tail @ q.T], dim=-1)

    return Isometry("orthogonal", fn, f"orthogonal map of R^{Q.shape[0]}")


def mobius_add64(a: Tensor, x: Tensor, c: float) -> Tensor:
    """``a (+)_c x`` in float64 (``a`` and ``x`` broadcast), the kit's own Möbius addition."""
    ax = (x * a).sum(-1, keepdim=True)
    x2 = (x * x).sum(-1, keepdim=True)
    a2 = (a * a).sum(-1, keepdim=True)
    num = (1 + 2 * c * ax + c * x2) * a + (1 - c * a2) * x
    den = 1 + 2 * c * ax + c * c * a2 * x2
    return num / den


def mobius_translation(a: Tensor, c: float) -> Isometry:
    """``x -> a (+)_c x``, the Möbius translation of the ball of curvature ``-c`` by ``a``.

    ``(+)_c`` is Möbius addition
    ``((1 + 2c<a,x> + c|x|^2) a + (1 - c|a|^2) x) / (1 + 2c<a,x> + c^2|a|^2|x|^2)``.
    """
    a = a.detach().to(torch.float64)

    def fn(x: Tensor) -> Tensor:
        return mobius_add64(a.to(x.device), x, c)

    return Isometry(
        "translation",
        fn,
        f"Möbius translation by a with sqrt(c)|a| = "
        f"{math.sqrt(c) * float(torch.linalg.vector_norm(a)):.3g}",
    )


def euclidean_translation(b: Tensor) -> Isometry:
    """``x -> x + b``."""
    b = b.detach().to(torch.float64)
    return Isometry(
        "translation",
        lambda x: x + b.to(x.device),
        f"translation by b with |b| = {float(torch.linalg.vector_norm(b)):.3g}",
    )


def lorentz_boost(direction: Tensor, rapidity: float) -> Isometry:
    """The Lorentz boost of rapidity ``beta`` along the unit space direction ``n``.

    ``x0' = cosh(beta) x0 + sinh(beta) <n, x_s>``,
    ``x_s' = x_s + (sinh(beta) x0 + (cosh(beta) - 1) <n, x_s>) n``, on points
    ``(..., D+1)`` with the time coordinate first (any curvature: it is linear).
    """
    n = direction.detach().to(torch.float64)
    n = n / torch.linalg.vector_norm(n)
    ch, sh = math.cosh(rapidity), math.sinh(rapidity)

    def fn(x: Tensor) -> Tensor:
        nn_ = n.to(x.device)
        x0, xs = x[..., :1], x[..., 1:]
        p = (xs * nn_).sum(-1, keepdim=True)
        return torch.cat([ch * x0 + sh * p, xs + (sh * x0 + (ch - 1) * p) * nn_], dim=-1)

    return Isometry("boost", fn, f"Lorentz boost of rapidity {rapidity:.3g}")


def boost_from_origin(X: Tensor, v: Tensor) -> Tensor:
    """The boost of the unit hyperboloid taking the origin ``(1, 0, ...)`` to ``X``, on ``v``.

    ``X, v: (..., D+1)`` float64, time first: ``B_X v = (X0 v0 + <X_s, v_s>,
    X_s v0 + v_s + <X_s, v_s> / (1 + X0) X_s)``.
    """
    X0, Xs = X[..., :1], X[..., 1:]
    v0, vs = v[..., :1], v[..., 1:]
    p = (Xs * vs).sum(-1, keepdim=True)
    return torch.cat([X0 * v0 + p, Xs * v0 + vs + p / (1 + X0) * Xs], dim=-1)


def lorentz_rotation(Q: Tensor) -> Isometry:
    """A rotation (or reflection) ``Q`` of the space coordinates, time coordinate kept."""
    iso = orthogonal(Q, offset=1)
    return Isometry("orthogonal", iso.fn, f"rotation of the space coordinates R^{Q.shape[0]}")
