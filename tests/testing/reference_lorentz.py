"""A small reference hyperboloid manifold, written for the kit's tests only.

``ToyLorentz(c)``: points ``(..., D+1)`` on ``-x0^2 + |x_1:|^2 = -1/c``, time coordinate first
(the convention hypergeo's Lorentz model will follow). It implements the documented manifold
interface with the difference forms that keep close pairs accurate (``u = x - y``,
``<x, y>_L = -1/c - <u, u>_L / 2``), so the kit's ``HyperboloidModel`` can be exercised before
hypergeo ships its own Lorentz class.
"""

from __future__ import annotations

import torch
from torch import Tensor


def minkowski(x: Tensor, y: Tensor, keepdim: bool = False) -> Tensor:
    """``<x, y>_L = -x0 y0 + <x_1:, y_1:>``."""
    p = x * y
    out = p[..., 1:].sum(-1, keepdim=True) - p[..., :1]
    return out if keepdim else out.squeeze(-1)


class ToyLorentz:
    """The hyperboloid of curvature ``-c`` (see the module docstring)."""

    def __init__(self, c: float = 1.0) -> None:
        self.c = float(c)

    def __repr__(self) -> str:
        return f"ToyLorentz(c={self.c:g})"

    def _s(self) -> float:
        return self.c**0.5

    def _chord2(self, x: Tensor, y: Tensor) -> Tensor:
        """``<x - y, x - y>_L >= 0`` (keepdim)."""
        u = x - y
        return minkowski(u, u, keepdim=True).clamp_min(0)

    @staticmethod
    def _sqrt(q: Tensor) -> Tensor:
        """``sqrt(q)`` with a zero (not infinite) gradient at ``q = 0``."""
        return q.clamp_min(torch.finfo(q.dtype).tiny).sqrt() * (q > 0)

    def inner(self, x: Tensor, u: Tensor, v: Tensor, keepdim: bool = False) -> Tensor:
        return minkowski(u, v, keepdim)

    def dist(self, x: Tensor, y: Tensor, keepdim: bool = False) -> Tensor:
        s = self._s()
        d = 2 / s * torch.asinh(s * self._sqrt(self._chord2(x, y)) / 2)
        return d if keepdim else d.squeeze(-1)

    def project(self, x: Tensor) -> Tensor:
        xs = x[..., 1:]
        x0 = torch.sqrt(1 / self.c + (xs * xs).sum(-1, keepdim=True))
        return torch.cat([x0, xs], dim=-1)

    def _tangent(self, x: Tensor, v: Tensor) -> Tensor:
        return v + self.c * minkowski(x, v, keepdim=True) * x

    def _boost(self, X: Tensor, v: Tensor, inverse: bool = False) -> Tensor:
        """The boost of the unit hyperboloid taking the origin to ``X`` (or back), on ``v``."""
        X0, Xs = X[..., :1], X[..., 1:]
        if inverse:
            Xs = -Xs
        v0, vs = v[..., :1], v[..., 1:]
        p = (Xs * vs).sum(-1, keepdim=True)
        return torch.cat([X0 * v0 + p, Xs * v0 + vs + p / (1 + X0) * Xs], dim=-1)

    def expmap(self, x: Tensor, u: Tensor) -> Tensor:
        """``exp_x(u) = B_x exp_o(B_x^-1 u)`` with the boost ``B_x`` (no e^(2 rho) cancellation)."""
        s = self._s()
        X, U = s * x, s * u
        V = self._boost(X, U, inverse=True)[..., 1:]  # tangent at the origin: (0, V)
        n = self._sqrt((V * V).sum(-1, keepdim=True))
        tiny = torch.finfo(x.dtype).tiny
        sinhc = torch.where(n > 1e-4, torch.sinh(n) / n.clamp_min(tiny), 1 + n * n / 6)
        p = torch.cat([torch.cosh(n), sinhc * V], dim=-1)
        return self.project(self._boost(X, p) / s)

    def logmap(self, x: Tensor, y: Tensor) -> Tensor:
        """``log_x(y) = B_x log_o(B_x^-1 y)``, the length from the accurate distance."""
        s = self._s()
        X = s * x
        P = self._boost(X, s * y, inverse=True)
        ps = P[..., 1:]
        pn = torch.linalg.vector_norm(ps, dim=-1, keepdim=True)
        d = s * self.dist(x, y, keepdim=True)  # unit-hyperboloid distance
        tiny = torch.finfo(x.dtype).tiny
        V = torch.where(pn > 0, d / pn.clamp_min(tiny), torch.ones_like(pn)) * ps
        U = self._boost(X, torch.cat([torch.zeros_like(pn), V], dim=-1))
        return self._tangent(x, U / s)

    def _origin(self, like: Tensor) -> Tensor:
        o = torch.zeros_like(like)
        o[..., 0] = 1 / self._s()
        return o

    def expmap0(self, u: Tensor) -> Tensor:
        return self.expmap(self._origin(u), u)

    def logmap0(self, y: Tensor) -> Tensor:
        return self.logmap(self._origin(y), y)

    def transp(self, x: Tensor, y: Tensor, v: Tensor) -> Tensor:
        # v + <y, v>_L / (1/c - <x, y>_L) (x + y), with 1/c - <x, y>_L = 2/c + q/2
        q = self._chord2(x, y)
        coef = minkowski(y, v, keepdim=True) / (2 / self.c + q / 2)
        return self._tangent(y, v + coef * (x + y))

    def egrad2rgrad(self, x: Tensor, g: Tensor) -> Tensor:
        h = torch.cat([-g[..., :1], g[..., 1:]], dim=-1)
        return self._tangent(x, h)

    def einstein_midpoint(
        self, x: Tensor, weights: Tensor | None = None, *, dim: int = -2, keepdim: bool = False
    ) -> Tensor:
        """The weighted Lorentzian centroid ``m / (sqrt(c) sqrt(-<m, m>_L))``, ``m = sum w x``.

        ``-<m, m>_L = sum_ij w_i w_j (1/c + <x_i - x_j, x_i - x_j>_L / 2)``: no cancellation.
        """
        x = x.movedim(dim, -2)
        w = torch.ones(x.shape[:-1], dtype=x.dtype) if weights is None else weights
        w = w.movedim(dim + 1, -1) if weights is not None and dim != -2 else w
        w = w.expand(x.shape[:-1])
        m = (w.unsqueeze(-1) * x).sum(-2)
        diff = x.unsqueeze(-2) - x.unsqueeze(-3)
        q = minkowski(diff, diff).clamp_min(0)
        ww = w.unsqueeze(-1) * w.unsqueeze(-2)
        neg = (ww * (1 / self.c + q / 2)).sum((-1, -2))
        out = self.project(
            m / (self._s() * neg.clamp_min(torch.finfo(x.dtype).tiny).sqrt().unsqueeze(-1))
        )
        return out.unsqueeze(dim) if keepdim else out
