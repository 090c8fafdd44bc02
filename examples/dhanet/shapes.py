"""Watertight, outward-oriented object meshes of graspable categories with signed distances.

Every shape is centred at the origin with its main axis along ``z``, in metres. The solids
of revolution (sphere, cylinder, capsule, cone, bottle) are built from a 2-D profile
``(rho, z)`` revolved about ``z``; their signed distance is the exact 2-D distance to that
profile polygon in the meridian half-plane (so it matches the faceted mesh to
within the faceting error ``r (1 - cos(pi / segments))``). The box and the torus have their
closed-form distances; the triaxial ellipsoid uses the first-order estimate
``k0 (k0 - 1) / k1`` with ``k0 = |p / r|, k1 = |p / r^2|`` (exact sign, exact on the surface).
Negative distance means inside.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = [
    "CATEGORIES",
    "Shape",
    "make_shape",
    "random_shape",
    "revolve",
    "sample_surface",
    "signed_volume",
]

SDF = Callable[[np.ndarray], np.ndarray]

#: The object categories of the synthetic data set.
CATEGORIES: tuple[str, ...] = (
    "sphere",
    "box",
    "cylinder",
    "capsule",
    "cone",
    "torus",
    "ellipsoid",
    "bottle",
)


@dataclass(frozen=True)
class Shape:
    """A closed triangle mesh ``verts (V, 3)`` float32 metres, ``faces (F, 3)`` int64 (outward,
    counter-clockwise seen from outside), its category, proportions and signed distance
    ``sdf(points (N, 3)) -> (N,)`` (metres, negative inside)."""

    category: str
    verts: np.ndarray
    faces: np.ndarray
    params: dict[str, float]
    sdf: SDF


def _ring_faces(n_rings: int, seg: int, offset: int) -> list[np.ndarray]:
    """Quads between consecutive rings of ``seg`` vertices, split into triangles."""
    out = []
    j = np.arange(seg)
    jn = (j + 1) % seg
    for i in range(n_rings - 1):
        a = offset + i * seg + j
        b = offset + i * seg + jn
        c = offset + (i + 1) * seg + j
        d = offset + (i + 1) * seg + jn
        out.append(np.stack([a, b, d], 1))
        out.append(np.stack([a, d, c], 1))
    return out


def revolve(profile: np.ndarray, segments: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """Mesh of the solid of revolution of an open profile ``(rho_i, z_i)``, ``rho_0 = rho_-1 = 0``
    (poles on the axis), ``z`` increasing from bottom to top; ``profile (P, 2) -> (verts (V, 3),
    faces (F, 3))`` with ``V = 2 + (P - 2) * segments``, closed and outward."""
    profile = np.asarray(profile, dtype=np.float64)
    if profile.ndim != 2 or profile.shape[1] != 2 or profile.shape[0] < 3:
        raise ValueError(f"profile: expected shape (P >= 3, 2), got {profile.shape}")
    if profile[0, 0] != 0 or profile[-1, 0] != 0 or (profile[1:-1, 0] <= 0).any():
        raise ValueError("profile: expected rho = 0 at both ends and rho > 0 in between")
    inner = profile[1:-1]
    phi = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    rings = np.stack(
        [
            inner[:, None, 0] * np.cos(phi)[None],
            inner[:, None, 0] * np.sin(phi)[None],
            np.broadcast_to(inner[:, None, 1], (len(inner), segments)),
        ],
        axis=-1,
    ).reshape(-1, 3)
    bottom = np.array([[0.0, 0.0, profile[0, 1]]])
    top = np.array([[0.0, 0.0, profile[-1, 1]]])
    verts = np.concatenate([bottom, rings, top])
    n_in = len(inner)
    j = np.arange(segments)
    jn = (j + 1) % segments
    faces = [np.stack([np.zeros(segments, int), 1 + jn, 1 + j], 1)]
    faces += _ring_faces(n_in, segments, 1)
    last = 1 + (n_in - 1) * segments
    top_id = len(verts) - 1
    faces.append(np.stack([np.full(segments, top_id), last + j, last + jn], 1))
    return verts.astype(np.float32), np.concatenate(faces).astype(np.int64)


def _segment_distance_2d(q: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance from points ``q (N, 2)`` to the closed polygon ``poly (M, 2)``'s edges -> (N,)."""
    a = poly
    b = np.roll(poly, -1, axis=0)
    ab = b - a
    t = ((q[:, None] - a[None]) * ab[None]).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-30)
    t = np.clip(t, 0.0, 1.0)
    closest = a[None] + t[..., None] * ab[None]
    return np.sqrt(((q[:, None] - closest) ** 2).sum(-1)).min(axis=1)


def _inside_polygon(q: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Even-odd point-in-polygon test, ``q (N, 2)``, ``poly (M, 2)`` -> (N,) bool."""
    a = poly
    b = np.roll(poly, -1, axis=0)
    qy = q[:, None, 1]
    crosses = (a[None, :, 1] > qy) != (b[None, :, 1] > qy)
    dy = b[:, 1] - a[:, 1]
    safe = np.where(np.abs(dy) < 1e-30, 1e-30, dy)
    x_at = a[None, :, 0] + (qy - a[None, :, 1]) * (b - a)[None, :, 0] / safe[None]
    hit = crosses & (q[:, None, 0] < x_at)
    return (hit.sum(axis=1) % 2) == 1


def _revolution_sdf(polygon: np.ndarray) -> SDF:
    """Signed distance of the solid swept by the closed meridian polygon ``(rho, z)``."""
    poly = np.asarray(polygon, dtype=np.float64)

    def sdf(p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, dtype=np.float64)
        q = np.stack([np.hypot(p[:, 0], p[:, 1]), p[:, 2]], axis=1)
        d = _segment_distance_2d(q, poly)
        return np.where(_inside_polygon(q, poly), -d, d)

    return sdf


def _closed_meridian(profile: np.ndarray) -> np.ndarray:
    """Close an axis-to-axis profile with its mirror at ``rho < 0`` so the even-odd test works
    on the axis too."""
    mirror = profile[::-1].copy()
    mirror[:, 0] *= -1
    return np.concatenate([profile, mirror[1:-1]])


def _arc(cz: float, r: float, a0: float, a1: float, n: int) -> np.ndarray:
    t = np.linspace(a0, a1, n)
    return np.stack([r * np.cos(t), cz + r * np.sin(t)], 1)


def _bevelled(rho: float, z0: float, z1: float, e: float) -> np.ndarray:
    """Cylinder-like profile with thin bevel rings so smoothed normals stay crisp at rims."""
    return np.array(
        [
            [0.0, z0],
            [0.5 * rho, z0],
            [rho - e, z0],
            [rho, z0 + e],
            [rho, z0 + 0.5 * (z1 - z0)],
            [rho, z1 - e],
            [rho - e, z1],
            [0.5 * rho, z1],
            [0.0, z1],
        ]
    )


def _revolution_shape(category: str, profile: np.ndarray, params: dict[str, float]) -> Shape:
    verts, faces = revolve(profile)
    return Shape(category, verts, faces, params, _revolution_sdf(_closed_meridian(profile)))


def _box(sx: float, sy: float, sz: float, n: int = 6) -> Shape:
    h = np.array([sx, sy, sz]) / 2
    e = 0.04
    g = np.concatenate([[-1.0, -1 + e], np.linspace(-1 + 3 * e, 1 - 3 * e, n), [1 - e, 1.0]])
    m = len(g)
    verts: list[np.ndarray] = []
    faces: list[np.ndarray] = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            u_ax, v_ax = [a for a in range(3) if a != axis]
            uu, vv = np.meshgrid(g, g, indexing="ij")
            pts = np.zeros((m * m, 3))
            pts[:, axis] = sign
            pts[:, u_ax] = uu.ravel()
            pts[:, v_ax] = vv.ravel()
            base = sum(len(v) for v in verts)
            idx = np.arange(m * m).reshape(m, m) + base
            a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
            c, d = idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()
            tri = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
            # (u, v, axis) right-handed for axis=0,2 and left-handed for axis=1 (u=0, v=2).
            flip = (sign < 0) != (axis == 1)
            faces.append(tri[:, ::-1] if flip else tri)
            verts.append(pts)
    allv = np.concatenate(verts)
    allf = np.concatenate(faces)
    # Weld the shared edge vertices so the mesh is watertight in the index sense.
    key = np.round(allv * 1e6).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    allv = allv[first] * h
    allf = inverse.reshape(-1)[allf]

    def sdf(p: np.ndarray) -> np.ndarray:
        q = np.abs(np.asarray(p, dtype=np.float64)) - h
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        return outside + np.minimum(q.max(axis=1), 0.0)

    return Shape(
        "box", allv.astype(np.float32), allf.astype(np.int64), {"sx": sx, "sy": sy, "sz": sz}, sdf
    )


def _torus(R: float, r: float, seg: int = 48, tube: int = 24) -> Shape:
    u = np.linspace(0, 2 * np.pi, seg, endpoint=False)
    v = np.linspace(0, 2 * np.pi, tube, endpoint=False)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    rho = R + r * np.cos(vv)
    verts = np.stack([rho * np.cos(uu), rho * np.sin(uu), r * np.sin(vv)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(seg), np.arange(tube), indexing="ij")
    a = (i * tube + j).ravel()
    b = (((i + 1) % seg) * tube + j).ravel()
    c = (i * tube + (j + 1) % tube).ravel()
    d = (((i + 1) % seg) * tube + (j + 1) % tube).ravel()
    faces = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])

    def sdf(p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, dtype=np.float64)
        q = np.stack([np.hypot(p[:, 0], p[:, 1]) - R, p[:, 2]], 1)
        return np.linalg.norm(q, axis=1) - r

    return Shape("torus", verts.astype(np.float32), faces.astype(np.int64), {"R": R, "r": r}, sdf)


def _ellipsoid(a: float, b: float, c: float) -> Shape:
    sphere = _arc(0.0, 1.0, -np.pi / 2, np.pi / 2, 25)
    sphere[0, 0] = sphere[-1, 0] = 0.0
    verts, faces = revolve(sphere)
    radii = np.array([a, b, c])
    verts = (verts * radii).astype(np.float32)

    def sdf(p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, dtype=np.float64)
        k0 = np.linalg.norm(p / radii, axis=1)
        k1 = np.maximum(np.linalg.norm(p / radii**2, axis=1), 1e-12)
        return k0 * (k0 - 1.0) / k1

    return Shape("ellipsoid", verts, faces, {"a": a, "b": b, "c": c}, sdf)


def make_shape(category: str, **params: float) -> Shape:
    """Build the named category with explicit proportions (metres); see :func:`random_shape`
    for the parameter names and ranges."""
    if category == "sphere":
        r = params["r"]
        prof = _arc(0.0, r, -np.pi / 2, np.pi / 2, 25)
        prof[0, 0] = prof[-1, 0] = 0.0
        return _revolution_shape(category, prof, params)
    if category == "box":
        return _box(params["sx"], params["sy"], params["sz"])
    if category == "cylinder":
        r, h = params["r"], params["h"]
        return _revolution_shape(category, _bevelled(r, -h / 2, h / 2, 0.04 * r), params)
    if category == "capsule":
        r, h = params["r"], params["h"]
        low = _arc(-h / 2, r, -np.pi / 2, 0.0, 10)
        high = _arc(h / 2, r, 0.0, np.pi / 2, 10)
        prof = np.concatenate([low, high])
        prof[0, 0] = prof[-1, 0] = 0.0
        return _revolution_shape(category, prof, params)
    if category == "cone":
        r0, r1, h = params["r_bottom"], params["r_top"], params["h"]
        e = 0.04 * min(r0, r1)
        prof = np.array(
            [
                [0.0, -h / 2],
                [0.5 * r0, -h / 2],
                [r0 - e, -h / 2],
                [r0, -h / 2 + e],
                [0.5 * (r0 + r1), 0.0],
                [r1, h / 2 - e],
                [r1 - e, h / 2],
                [0.5 * r1, h / 2],
                [0.0, h / 2],
            ]
        )
        return _revolution_shape(category, prof, params)
    if category == "torus":
        return _torus(params["R"], params["r"])
    if category == "ellipsoid":
        return _ellipsoid(params["a"], params["b"], params["c"])
    if category == "bottle":
        r, h, neck = params["r"], params["h"], params["neck"]
        z0, z_sh, z_top = -h / 2, h / 2 - 0.35 * h, h / 2
        e = 0.04 * r
        shoulder = np.linspace(0, 1, 8)[1:-1]
        rho_sh = neck + (r - neck) * 0.5 * (1 + np.cos(np.pi * shoulder))
        z_s = z_sh + (z_top - 0.12 * h - z_sh) * shoulder
        prof = np.concatenate(
            [
                [[0.0, z0], [0.5 * r, z0], [r - e, z0], [r, z0 + e], [r, 0.0], [r, z_sh]],
                np.stack([rho_sh, z_s], 1),
                [[neck, z_top - 0.12 * h], [neck, z_top - e], [neck - e, z_top]],
                [[0.5 * neck, z_top], [0.0, z_top]],
            ]
        )
        return _revolution_shape(category, prof, params)
    raise ValueError(f"category: expected one of {CATEGORIES}, got {category!r}")


def random_shape(category: str, rng: np.random.Generator) -> Shape:
    """A shape of ``category`` with randomised, hand-sized proportions (metres): diameters of
    4-9 cm, lengths of 6-20 cm."""
    u = rng.uniform
    if category == "sphere":
        return make_shape(category, r=u(0.025, 0.045))
    if category == "box":
        return make_shape(category, sx=u(0.04, 0.08), sy=u(0.03, 0.07), sz=u(0.05, 0.16))
    if category == "cylinder":
        return make_shape(category, r=u(0.02, 0.04), h=u(0.06, 0.18))
    if category == "capsule":
        return make_shape(category, r=u(0.018, 0.035), h=u(0.04, 0.12))
    if category == "cone":
        r0 = u(0.025, 0.045)
        return make_shape(category, r_bottom=r0, r_top=r0 * u(0.2, 0.8), h=u(0.06, 0.15))
    if category == "torus":
        r = u(0.01, 0.02)
        return make_shape(category, R=r + u(0.02, 0.035), r=r)
    if category == "ellipsoid":
        return make_shape(category, a=u(0.02, 0.04), b=u(0.025, 0.045), c=u(0.04, 0.08))
    if category == "bottle":
        r = u(0.025, 0.04)
        return make_shape(category, r=r, h=u(0.12, 0.2), neck=r * u(0.3, 0.5))
    raise ValueError(f"category: expected one of {CATEGORIES}, got {category!r}")


def signed_volume(verts: np.ndarray, faces: np.ndarray) -> float:
    """Enclosed volume ``sum_f det(a, b, c) / 6``; positive for outward faces, ``verts (V, 3)``,
    ``faces (F, 3)``."""
    v = np.asarray(verts, dtype=np.float64)
    a, b, c = v[faces[:, 0]], v[faces[:, 1]], v[faces[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def sample_surface(
    verts: np.ndarray, faces: np.ndarray, n: int, rng: np.random.Generator
) -> np.ndarray:
    """``n`` points uniform on the surface (area-weighted face choice, uniform barycentrics);
    ``verts (V, 3), faces (F, 3) -> (n, 3)`` float32."""
    v = np.asarray(verts, dtype=np.float64)
    a, b, c = v[faces[:, 0]], v[faces[:, 1]], v[faces[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    if n < 1 or area.sum() <= 0:
        raise ValueError(f"n: expected >= 1 on a mesh of positive area, got n={n}")
    f = rng.choice(len(faces), size=n, p=area / area.sum())
    r1 = np.sqrt(rng.random(n))
    r2 = rng.random(n)
    pts = (1 - r1)[:, None] * a[f] + (r1 * (1 - r2))[:, None] * b[f] + (r1 * r2)[:, None] * c[f]
    return pts.astype(np.float32)
