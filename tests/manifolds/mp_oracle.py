"""Slow, obvious reference implementations of the Poincaré-ball ops in mpmath (50 digits).

Textbook formulas (Ungar 2008; Ganea et al. 2018), written independently of
``hypergeo.poincare``: ``dist`` by the ``arcosh`` form, ``logmap`` through ``(-x) (+) y``,
``gyration`` by its definition ``-(u (+) v) (+) (u (+) (v (+) w))``, the midpoint through the
Klein model. Vectors are lists of ``mpf``; ``evaluate`` maps an oracle over float64 rows.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import mpmath
import torch
from mpmath import mpf
from torch import Tensor

mpmath.mp.dps = 50

Vec = list


def vec(t: Tensor) -> Vec:
    """A 1-d float64 tensor as an exact list of ``mpf``."""
    return [mpf(float(v)) for v in t.tolist()]


def dot(x: Vec, y: Vec) -> mpf:
    return mpmath.fsum(a * b for a, b in zip(x, y, strict=True))


def sq(x: Vec) -> mpf:
    return dot(x, x)


def nrm(x: Vec) -> mpf:
    return mpmath.sqrt(sq(x))


def lin(a: mpf, x: Vec, b: mpf | int = 0, y: Vec | None = None) -> Vec:
    """``a x + b y``."""
    if y is None:
        return [a * t for t in x]
    return [a * s + b * t for s, t in zip(x, y, strict=True)]


def neg(x: Vec) -> Vec:
    return [-t for t in x]


def mobius_add(x: Vec, y: Vec, c: mpf) -> Vec:
    xy, x2, y2 = dot(x, y), sq(x), sq(y)
    den = 1 + 2 * c * xy + c * c * x2 * y2
    return lin((1 + 2 * c * xy + c * y2) / den, x, (1 - c * x2) / den, y)


def lambda_x(x: Vec, c: mpf) -> mpf:
    return 2 / (1 - c * sq(x))


def expmap0(u: Vec, c: mpf) -> Vec:
    s, n = mpmath.sqrt(c), nrm(u)
    return lin(mpmath.tanh(s * n) / (s * n), u) if n else u


def logmap0(y: Vec, c: mpf) -> Vec:
    s, n = mpmath.sqrt(c), nrm(y)
    return lin(mpmath.atanh(s * n) / (s * n), y) if n else y


def expmap(x: Vec, u: Vec, c: mpf) -> Vec:
    s, n = mpmath.sqrt(c), nrm(u)
    if not n:
        return x
    return mobius_add(x, lin(mpmath.tanh(s * lambda_x(x, c) * n / 2) / (s * n), u), c)


def logmap(x: Vec, y: Vec, c: mpf) -> Vec:
    s = mpmath.sqrt(c)
    w = mobius_add(neg(x), y, c)
    n = nrm(w)
    if not n:
        return w
    return lin(2 / (s * lambda_x(x, c)) * mpmath.atanh(s * n) / n, w)


def dist(x: Vec, y: Vec, c: mpf) -> mpf:
    s = mpmath.sqrt(c)
    diff = lin(mpf(1), x, mpf(-1), y)
    arg = 1 + 2 * c * sq(diff) / ((1 - c * sq(x)) * (1 - c * sq(y)))
    return mpmath.acosh(arg) / s


def mobius_scalar_mul(r: mpf, x: Vec, c: mpf) -> Vec:
    s, n = mpmath.sqrt(c), nrm(x)
    return lin(mpmath.tanh(r * mpmath.atanh(s * n)) / (s * n), x) if n else x


def mobius_matvec(M: Sequence[Vec], x: Vec, c: mpf) -> Vec:
    s, n = mpmath.sqrt(c), nrm(x)
    mx = [dot(row, x) for row in M]
    m = nrm(mx)
    if not m:
        return mx
    return lin(mpmath.tanh(m / n * mpmath.atanh(s * n)) / (s * m), mx)


def gyration(u: Vec, v: Vec, w: Vec, c: mpf) -> Vec:
    return mobius_add(neg(mobius_add(u, v, c)), mobius_add(u, mobius_add(v, w, c), c), c)


def transp(x: Vec, y: Vec, v: Vec, c: mpf) -> Vec:
    return lin(lambda_x(x, c) / lambda_x(y, c), gyration(y, neg(x), v, c))


def inner(x: Vec, u: Vec, v: Vec, c: mpf) -> mpf:
    return lambda_x(x, c) ** 2 * dot(u, v)


def egrad2rgrad(x: Vec, g: Vec, c: mpf) -> Vec:
    return lin(1 / lambda_x(x, c) ** 2, g)


def poincare_to_klein(x: Vec, c: mpf) -> Vec:
    return lin(2 / (1 + c * sq(x)), x)


def klein_to_poincare(k: Vec, c: mpf) -> Vec:
    return lin(1 / (1 + mpmath.sqrt(1 - c * sq(k))), k)


def einstein_midpoint(xs: Sequence[Vec], ws: Sequence[mpf], c: mpf) -> Vec:
    """Klein route: ``sum w_i gamma_i k_i / sum w_i gamma_i``, back to the ball."""
    ks = [poincare_to_klein(x, c) for x in xs]
    gam = [1 / mpmath.sqrt(1 - c * sq(k)) for k in ks]
    tot = mpmath.fsum(w * g for w, g in zip(ws, gam, strict=True))
    dim = len(xs[0])
    mk = [
        mpmath.fsum(w * g * k[i] for w, g, k in zip(ws, gam, ks, strict=True)) / tot
        for i in range(dim)
    ]
    return klein_to_poincare(mk, c)


def evaluate(fn: Callable[..., Vec | mpf], *rows: Tensor, c: float) -> Tensor:
    """Apply ``fn(row_1, ..., row_k, c)`` to each leading index of ``(n, D)`` float64 tensors."""
    out = []
    for parts in zip(*rows, strict=True):
        res = fn(*[vec(p) for p in parts], mpf(c))
        out.append([float(t) for t in res] if isinstance(res, list) else float(res))
    return torch.tensor(out, dtype=torch.float64)


# --------------------------------------------------------------------------------------------
# the hyperboloid (textbook formulas: Minkowski products, arcosh, Law et al. 2019)
# --------------------------------------------------------------------------------------------
# A point row (x0, x_1:) is read as hypergeo reads it: x0 := sqrt(1/c + |x_1:|^2) in mpmath
# (the given x0 only has to agree to rounding); a tangent vector u at x likewise has
# u0 := <x_1:, u_1:> / x0. Every other formula is the textbook one, in 50 digits.


def minkowski(u: Vec, v: Vec) -> mpf:
    """``<u, v>_L = -u0 v0 + <u_1:, v_1:>``."""
    return -u[0] * v[0] + dot(u[1:], v[1:])


def lorentz_point(x: Vec, c: mpf) -> Vec:
    """``x`` with its time coordinate recomputed from the spatial part."""
    return [mpmath.sqrt(1 / c + sq(x[1:])), *list(x[1:])]


def lorentz_tangent(x: Vec, u: Vec, c: mpf) -> Vec:
    """``u`` made tangent at ``x`` by ``u0 = <x_1:, u_1:> / x0``."""
    x = lorentz_point(x, c)
    return [dot(x[1:], u[1:]) / x[0], *list(u[1:])]


def lorentz_dist(x: Vec, y: Vec, c: mpf) -> mpf:
    x, y = lorentz_point(x, c), lorentz_point(y, c)
    return mpmath.acosh(-c * minkowski(x, y)) / mpmath.sqrt(c)


def lorentz_dist0(x: Vec, c: mpf) -> mpf:
    """``arcosh(-c <x, o>_L) / sqrt(c) = arcosh(sqrt(c) x0) / sqrt(c)``."""
    return mpmath.acosh(mpmath.sqrt(1 + c * sq(x[1:]))) / mpmath.sqrt(c)


def lorentz_norm(x: Vec, u: Vec, c: mpf) -> mpf:
    u = lorentz_tangent(x, u, c)
    return mpmath.sqrt(minkowski(u, u))


def lorentz_inner(x: Vec, u: Vec, v: Vec, c: mpf) -> mpf:
    return minkowski(lorentz_tangent(x, u, c), lorentz_tangent(x, v, c))


def lorentz_expmap(x: Vec, u: Vec, c: mpf) -> Vec:
    x, u = lorentz_point(x, c), lorentz_tangent(x, u, c)
    s, n = mpmath.sqrt(c), mpmath.sqrt(minkowski(u, u))
    if not n:
        return x
    return lin(mpmath.cosh(s * n), x, mpmath.sinh(s * n) / (s * n), u)


def lorentz_expmap0(u: Vec, c: mpf) -> Vec:
    return lorentz_expmap([1 / mpmath.sqrt(c)] + [mpf(0)] * (len(u) - 1), u, c)


def lorentz_logmap(x: Vec, y: Vec, c: mpf) -> Vec:
    x, y = lorentz_point(x, c), lorentz_point(y, c)
    w = lin(mpf(1), y, c * minkowski(x, y), x)  # y + c <x, y> x: the projection onto T_x
    n = mpmath.sqrt(max(minkowski(w, w), mpf(0)))  # (-1e-50 for y = x)
    if not n:
        return [mpf(0)] * len(x)
    return lin(lorentz_dist(x, y, c) / n, w)


def lorentz_logmap0(y: Vec, c: mpf) -> Vec:
    return lorentz_logmap([1 / mpmath.sqrt(c)] + [mpf(0)] * (len(y) - 1), y, c)


def lorentz_transp(x: Vec, y: Vec, v: Vec, c: mpf) -> Vec:
    """``v + <y, v>_L / (1/c - <x, y>_L) (x + y)``."""
    v = lorentz_tangent(x, v, c)
    x, y = lorentz_point(x, c), lorentz_point(y, c)
    coef = minkowski(y, v) / (1 / c - minkowski(x, y))
    return lin(mpf(1), v, coef, lin(mpf(1), x, mpf(1), y))


def lorentz_proju(x: Vec, v: Vec, c: mpf) -> Vec:
    x = lorentz_point(x, c)
    return lin(mpf(1), v, c * minkowski(x, v), x)


def lorentz_egrad2rgrad(x: Vec, g: Vec, c: mpf) -> Vec:
    return lorentz_proju(x, [-g[0], *list(g[1:])], c)


def lorentz_centroid(xs: Sequence[Vec], ws: Sequence[mpf], c: mpf) -> Vec:
    """``z / (sqrt(c) sqrt(-<z, z>_L))``, ``z = sum w_i x_i`` (Law et al. 2019)."""
    pts = [lorentz_point(x, c) for x in xs]
    z = [mpmath.fsum(w * p[i] for w, p in zip(ws, pts, strict=True)) for i in range(len(pts[0]))]
    return lin(1 / (mpmath.sqrt(c) * mpmath.sqrt(-minkowski(z, z))), z)


def lorentz_to_poincare(x: Vec, c: mpf) -> Vec:
    x = lorentz_point(x, c)
    return lin(1 / (1 + mpmath.sqrt(c) * x[0]), x[1:])


def poincare_to_lorentz(p: Vec, c: mpf) -> Vec:
    p2 = sq(p)
    return [(1 + c * p2) / (mpmath.sqrt(c) * (1 - c * p2)), *lin(2 / (1 - c * p2), p)]
