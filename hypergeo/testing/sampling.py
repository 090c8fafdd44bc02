"""Examples as primitive random numbers (:class:`Latent`) and their points (:class:`Case`).

One example row holds three points ``x, y, z`` (``y`` drawn close to ``x`` in a third of
the rows, for the cancellations of close pairs), two tangent vectors ``u, v`` at ``x``,
three midpoint weights, one ambient vector ``p`` (for ``project``) and one Euclidean
gradient ``g``. Every number is drawn in float64 from a ``torch.Generator`` (seeded runs) or
by hypothesis (:mod:`hypergeo.testing.strategies`); the model spec turns them into points,
so both engines draw the same kinds of examples and both shrink the same numbers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import torch
from torch import Tensor

from .isometries import Isometry
from .models import ModelSpec

__all__ = ["Case", "Latent", "draw_latent"]

_F64 = torch.float64
#: Point slots (x, y, z) and tangent slots (u, v) of one example.
N_POINTS, N_TANGENTS = 3, 2
#: Tangent-length regimes: ``moderate`` ``max_len * t``, ``short`` ``10^-(2 + 6t)``.
TANGENT_REGIMES = ("moderate", "short")


@dataclass
class Latent:
    """The primitive numbers of ``n`` examples of a ``dim``-dimensional model (float64, CPU).

    ``regime (n, 3)`` indexes the spec's regimes; ``t (n, 3)`` in ``[0, 1]``;
    ``direction (n, 3, A)`` in ``[-1, 1]``; ``tregime``, ``tlen (n, 2)`` and
    ``tdirection (n, 2, A)`` the same for the tangent vectors; ``weights (n, 3)`` in
    ``[0, 1]`` (used as ``0.1 + 0.9 w``); ``amb_t (n,)`` and ``amb_dir (n, A)`` the ambient
    vector; ``close (n,)`` 1 where ``y`` is drawn near ``x`` (its own numbers then place it
    at the distance of an ``origin``-regime point from the origin); ``iso_seed`` the seed of
    the random isometries.
    """

    dim: int
    regime: Tensor
    t: Tensor
    direction: Tensor
    tregime: Tensor
    tlen: Tensor
    tdirection: Tensor
    weights: Tensor
    amb_t: Tensor
    amb_dir: Tensor
    close: Tensor
    iso_seed: int = 0

    @property
    def n(self) -> int:
        return int(self.t.shape[0])

    def rows(self, index: Tensor | list[int] | slice) -> Latent:
        """The examples ``index`` only."""
        return replace(
            self,
            regime=self.regime[index],
            t=self.t[index],
            direction=self.direction[index],
            tregime=self.tregime[index],
            tlen=self.tlen[index],
            tdirection=self.tdirection[index],
            weights=self.weights[index],
            amb_t=self.amb_t[index],
            amb_dir=self.amb_dir[index],
            close=self.close[index],
        )


def draw_latent(
    spec: ModelSpec,
    dim: int,
    n: int,
    generator: torch.Generator,
    regimes: tuple[int, ...] | None = None,
) -> Latent:
    """``n`` random examples; ``regimes`` restricts the point regimes (indices into the spec's)."""
    A = spec.ambient_dim(dim)
    allowed = torch.tensor(regimes if regimes is not None else range(len(spec.regimes)))

    def u(*shape: int) -> Tensor:
        return torch.rand(shape, generator=generator, dtype=_F64)

    pick = torch.randint(len(allowed), (n, N_POINTS), generator=generator)
    return Latent(
        dim=dim,
        regime=allowed[pick],
        t=u(n, N_POINTS),
        direction=2 * u(n, N_POINTS, A) - 1,
        tregime=torch.randint(len(TANGENT_REGIMES), (n, N_TANGENTS), generator=generator),
        tlen=u(n, N_TANGENTS),
        tdirection=2 * u(n, N_TANGENTS, A) - 1,
        weights=u(n, N_POINTS),
        amb_t=u(n),
        amb_dir=2 * u(n, A) - 1,
        close=(u(n) < 1 / 3).to(torch.int64),
        iso_seed=int(torch.randint(2**31 - 1, (), generator=generator)),
    )


@dataclass
class Case:
    """The materialised examples: tensors of the checked dtype and device, rows = examples.

    ``x, y, z: (n, A)`` points; ``u, v: (n, A)`` tangent at ``x``; ``u0, v0`` the same
    lengths and directions at the origin ``o (A,)``; ``w: (n, 3)`` positive weights;
    ``p: (n, A)`` ambient vectors; ``g: (n, A)`` Euclidean gradients; ``isometries`` to apply
    (drawn on first use).
    """

    dim: int
    x: Tensor
    y: Tensor
    z: Tensor
    u: Tensor
    v: Tensor
    u0: Tensor
    v0: Tensor
    o: Tensor
    w: Tensor
    p: Tensor
    g: Tensor
    regimes: list[tuple[str, str, str]]
    isometry_source: Callable[[], list[Isometry]]
    _isometries: list[Isometry] | None = field(default=None, repr=False)

    @property
    def isometries(self) -> list[Isometry]:
        if self._isometries is None:
            self._isometries = list(self.isometry_source())
        return self._isometries

    @property
    def n(self) -> int:
        return int(self.x.shape[0])

    def describe(self, row: int = 0) -> dict[str, object]:
        """The example ``row`` as plain lists (for failure reports)."""

        def lst(t: Tensor) -> list[float]:
            return [float(v) for v in t[row].detach().cpu().double()]

        return {
            "dim": self.dim,
            "regimes of x, y, z": ", ".join(self.regimes[row]),
            "x": lst(self.x),
            "y": lst(self.y),
            "z": lst(self.z),
            "u": lst(self.u),
            "v": lst(self.v),
            "weights": lst(self.w),
        }


def tangent_lengths(latent: Latent, max_len: float) -> Tensor:
    """Riemannian lengths (units of ``R``) ``(n, 2)`` of the tangent slots."""
    moderate = max_len * latent.tlen
    short = 10.0 ** (-2.0 - 6.0 * latent.tlen)
    return torch.where(latent.tregime == 0, moderate, short)


def materialise(
    spec: ModelSpec,
    manifold: object,
    latent: Latent,
    dtype: torch.dtype,
    device: torch.device | str | None,
    isometries: list[Isometry] | None,
    max_len: float,
) -> Case:
    """Turn ``latent`` into a :class:`Case` of ``dtype`` on ``device``."""
    n, dim = latent.n, latent.dim
    pts = spec.points(
        manifold,
        latent.regime.reshape(-1),
        latent.t.reshape(-1),
        latent.direction.reshape(n * N_POINTS, -1),
        dtype,
    ).reshape(n, N_POINTS, -1)
    x, y, z = pts.unbind(1)
    near = latent.close.bool()
    if bool(near.any()) and "origin" in spec.regimes:
        w = spec.points(
            manifold,
            torch.full((n,), spec.regimes.index("origin")),
            latent.t[:, 1],
            latent.direction[:, 1],
            _F64,
        )
        moved = spec.from_origin(manifold, x.to(_F64), w)
        if moved is not None:
            y = torch.where(near.unsqueeze(-1), moved.to(dtype), y)
    lengths = tangent_lengths(latent, max_len)
    o = spec.origin(manifold, dim, dtype)
    u = spec.tangents(manifold, x, lengths[:, 0], latent.tdirection[:, 0])
    v = spec.tangents(manifold, x, lengths[:, 1], latent.tdirection[:, 1])
    oo = o.expand(n, -1)
    u0 = spec.tangents(manifold, oo, lengths[:, 0], latent.tdirection[:, 0])
    v0 = spec.tangents(manifold, oo, lengths[:, 1], latent.tdirection[:, 1])
    p = spec.ambient(manifold, latent.amb_t, latent.amb_dir, dtype)
    g = latent.tdirection[:, 1].to(dtype) / spec.scale(manifold)
    w = (0.1 + 0.9 * latent.weights).to(dtype)

    def isometry_source() -> list[Isometry]:
        if isometries is not None:
            return list(isometries)
        gen = torch.Generator().manual_seed(latent.iso_seed)
        return spec.isometries(manifold, dim, gen)

    dev = torch.device(device) if device is not None else torch.device("cpu")
    return Case(
        dim=dim,
        x=x.to(dev),
        y=y.to(dev),
        z=z.to(dev),
        u=u.to(dev),
        v=v.to(dev),
        u0=u0.to(dev),
        v0=v0.to(dev),
        o=o.to(dev),
        w=w.to(dev),
        p=p.to(dev),
        g=g.to(dev),
        isometry_source=isometry_source,
        regimes=[
            (
                spec.regimes[int(r[0])],
                "near x" if int(cl) else spec.regimes[int(r[1])],
                spec.regimes[int(r[2])],
            )
            for r, cl in zip(latent.regime, latent.close, strict=True)
        ],
    )
