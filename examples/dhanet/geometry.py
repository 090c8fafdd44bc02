"""Exact mesh queries in torch for the DHANet metrics: point-to-triangle distance, generalised
winding numbers, solid voxelisation by ray parity, and watertightness checks.

Single-mesh kernels take ``points (P, 3)``, ``verts (V, 3)``, ``faces (F, 3)`` and are chunked
over points so that memory stays ``O(chunk * F)``. Degenerate faces (repeated indices, e.g.
``(0, 0, 0)`` padding) contribute nothing to winding numbers or ray crossings and are ignored
by the watertightness check.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import torch
from torch import Tensor

__all__ = [
    "MeshWarning",
    "boundary_loops",
    "check_watertight",
    "close_holes",
    "closest_point_on_mesh",
    "is_watertight",
    "voxelize_solid",
    "winding_number",
]

_PAIRS_PER_CHUNK = 1 << 19


class MeshWarning(UserWarning):
    """A mesh property (e.g. not watertight) that makes a metric approximate."""


def _check_points(x: Tensor, name: str) -> None:
    if x.dim() != 2 or x.shape[-1] != 3:
        raise ValueError(f"{name}: expected shape (N, 3), got {tuple(x.shape)}")


def _chunks(n_points: int, n_faces: int) -> int:
    return max(1, _PAIRS_PER_CHUNK // max(n_faces, 1))


def _closest_on_triangles(p: Tensor, a: Tensor, b: Tensor, c: Tensor) -> Tensor:
    """Closest point of each triangle to each point (Ericson's region test); ``(P, F, 3)``.

    ``p: (P, 1, 3)``, ``a, b, c: (1, F, 3)``.
    """
    ab, ac = b - a, c - a
    ap, bp, cp = p - a, p - b, p - c
    d1, d2 = (ab * ap).sum(-1), (ac * ap).sum(-1)
    d3, d4 = (ab * bp).sum(-1), (ac * bp).sum(-1)
    d5, d6 = (ab * cp).sum(-1), (ac * cp).sum(-1)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    tiny = torch.finfo(p.dtype).tiny

    def safe(num: Tensor, den: Tensor) -> Tensor:
        return (num / torch.where(den.abs() > tiny, den, torch.ones_like(den))).clamp(0.0, 1.0)

    denom = va + vb + vc
    v_in, w_in = safe(vb, denom), safe(vc, denom)
    out = a + ab * v_in.unsqueeze(-1) + ac * w_in.unsqueeze(-1)  # interior
    w_bc = safe(d4 - d3, (d4 - d3) + (d5 - d6))
    m = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
    out = torch.where(m.unsqueeze(-1), b + (c - b) * w_bc.unsqueeze(-1), out)
    m = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    out = torch.where(m.unsqueeze(-1), a + ac * safe(d2, d2 - d6).unsqueeze(-1), out)
    m = (d6 >= 0) & (d5 <= d6)
    out = torch.where(m.unsqueeze(-1), c.expand_as(out), out)
    m = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    out = torch.where(m.unsqueeze(-1), a + ab * safe(d1, d1 - d3).unsqueeze(-1), out)
    m = (d3 >= 0) & (d4 <= d3)
    out = torch.where(m.unsqueeze(-1), b.expand_as(out), out)
    m = (d1 <= 0) & (d2 <= 0)
    return torch.where(m.unsqueeze(-1), a.expand_as(out), out)


def closest_point_on_mesh(points: Tensor, verts: Tensor, faces: Tensor) -> tuple[Tensor, Tensor]:
    """Exact distance ``min_f |p - closest_f(p)|`` to a triangle mesh, and the closest point.

    Triangles are pruned with bounding spheres: a triangle with centroid ``c_f`` and radius
    ``r_f`` can only be closest if ``|p - c_f| - r_f <= min_v |p - v|`` (the nearest vertex is
    an upper bound), so the exact region test runs on a few candidates per point.
    ``points (P, 3)``, ``verts (V, 3)``, ``faces (F, 3)`` -> ``dist (P,)``, ``closest (P, 3)``.
    """
    _check_points(points, "points")
    _check_points(verts, "verts")
    if faces.dim() != 2 or faces.shape[-1] != 3 or faces.shape[0] == 0:
        raise ValueError(f"faces: expected shape (F, 3) with F > 0, got {tuple(faces.shape)}")
    faces = faces.long()
    tri = verts[faces]  # (F, 3, 3)
    centre = tri.mean(1)
    radius = (tri - centre[:, None]).norm(dim=-1).amax(1)
    used = torch.unique(faces)
    dists, closest = [], []
    for p in points.split(_chunks(points.shape[0], faces.shape[0])):
        upper = torch.cdist(p, verts[used], compute_mode="donot_use_mm_for_euclid_dist").amin(1)
        lower = torch.cdist(p, centre, compute_mode="donot_use_mm_for_euclid_dist") - radius
        k = int((lower <= upper[:, None] * (1 + 1e-5) + 1e-6).sum(1).max())
        cand = lower.topk(k, dim=1, largest=False).indices  # (P, k)
        t = tri[cand]  # (P, k, 3, 3)
        q = _closest_on_triangles(p[:, None], t[:, :, 0], t[:, :, 1], t[:, :, 2])
        d2 = ((q - p[:, None]) ** 2).sum(-1)
        best = d2.argmin(1)
        dists.append(d2.gather(1, best[:, None]).squeeze(1).sqrt())
        closest.append(q[torch.arange(p.shape[0], device=p.device), best])
    if not dists:
        return points.new_zeros(0), points.new_zeros(0, 3)
    return torch.cat(dists), torch.cat(closest)


def winding_number(points: Tensor, verts: Tensor, faces: Tensor) -> Tensor:
    """Generalised winding number ``w(p) = sum_f Omega_f(p) / (4 pi)`` (Jacobson et al. 2013).

    ``Omega_f`` is the signed solid angle of triangle ``f = (A, B, C)`` seen from ``p``
    (Van Oosterom-Strackee: ``tan(Omega/2) = det[a b c] / (|a||b||c| + (a.b)|c| + (a.c)|b| +
    (b.c)|a|)`` with ``a = A - p``...). ``w = 1`` inside and ``0`` outside a closed,
    outward-oriented mesh, fractional near holes. Every pairwise term is expanded into
    matrix products (``a.b = A.B - p.(A + B) + |p|^2``, ``det[a b c] = det[A B C] -
    p.(A x B + B x C + C x A)``), evaluated in the dtype of ``points`` about the mesh
    centre (float32 resolves the inside of a 100 mm object to about 1e-3 mm from its surface).
    ``points (P, 3)``, ``verts (V, 3)``, ``faces (F, 3)`` -> ``(P,)``.
    """
    _check_points(points, "points")
    _check_points(verts, "verts")
    dt = points.dtype if points.is_floating_point() else torch.get_default_dtype()
    tri = verts[faces.long()].to(dt)
    centre = 0.5 * (tri.reshape(-1, 3).amin(0) + tri.reshape(-1, 3).amax(0))
    A, B, C = (tri[:, k] - centre for k in range(3))  # (F, 3)
    AA, BB, CC = (A * A).sum(-1), (B * B).sum(-1), (C * C).sum(-1)
    AB, AC, BC = (A * B).sum(-1), (A * C).sum(-1), (B * C).sum(-1)
    det0 = (A * torch.cross(B, C, dim=-1)).sum(-1)
    G = torch.stack(
        [A, B, C, A + B, A + C, B + C,
         torch.cross(A, B, dim=-1) + torch.cross(B, C, dim=-1) + torch.cross(C, A, dim=-1)],
        dim=0,
    ).transpose(1, 2)  # (7, 3, F)  # fmt: skip
    out = []
    for p in points.split(_chunks(points.shape[0], faces.shape[0])):
        p = p.to(dt) - centre
        pp = (p * p).sum(-1, keepdim=True)  # (P, 1)
        dots = p @ G  # (7, P, F)
        la = (AA - 2 * dots[0] + pp).clamp_min(0).sqrt()
        lb = (BB - 2 * dots[1] + pp).clamp_min(0).sqrt()
        lc = (CC - 2 * dots[2] + pp).clamp_min(0).sqrt()
        ab = AB - dots[3] + pp
        ac = AC - dots[4] + pp
        bc = BC - dots[5] + pp
        det = det0 - dots[6]
        den = la * lb * lc + ab * lc + ac * lb + bc * la
        out.append(torch.atan2(det, den).sum(1) / (2 * math.pi))
    return torch.cat(out) if out else points.new_zeros(0)


def voxelize_solid(
    verts: Tensor, faces: Tensor, origin: Tensor, pitch: float, shape: tuple[int, int, int]
) -> Tensor:
    """Voxels whose centre lies inside a closed mesh, by the parity of ``+z`` ray crossings.

    Voxel ``(i, j, k)`` has centre ``origin + pitch * (i, j, k)``. Every triangle's ``xy`` box
    enumerates the voxel columns it may cross, the crossing depth is interpolated, and a
    cumulative sum along ``z`` counts the crossings below each centre: ``O(pairs + voxels)``.
    ``verts (V, 3)``, ``faces (F, 3)``, ``origin (3,)`` -> ``(nx, ny, nz)`` bool.
    """
    nx, ny, nz = shape
    dev = verts.device
    rel = (verts.double() - origin.double()) / pitch  # voxel units, centres at integers
    tri = rel[faces.long()]  # (F, 3, 3)
    lo = tri[..., :2].amin(1).ceil().clamp(min=0)
    hi = tri[..., :2].amax(1).floor()
    hi = torch.minimum(hi, torch.tensor([nx - 1, ny - 1], dtype=hi.dtype, device=dev))
    n_ij = (hi - lo + 1).clamp(min=0).long()
    counts = n_ij[:, 0] * n_ij[:, 1]
    keep = counts > 0
    grid = torch.zeros(nx * ny, nz + 1, dtype=torch.int32, device=dev)
    if keep.any():
        tri, lo, n_ij, counts = tri[keep], lo[keep].long(), n_ij[keep], counts[keep]
        fid = torch.repeat_interleave(torch.arange(len(counts), device=dev), counts)
        start = torch.cumsum(counts, 0) - counts
        off = torch.arange(int(counts.sum()), device=dev) - start[fid]
        i = lo[fid, 0] + off // n_ij[fid, 1]
        j = lo[fid, 1] + off % n_ij[fid, 1]
        t = tri[fid]
        px, py = i.double(), j.double()
        x0, y0 = t[:, 0, 0], t[:, 0, 1]
        x1, y1 = t[:, 1, 0], t[:, 1, 1]
        x2, y2 = t[:, 2, 0], t[:, 2, 1]
        e0 = (x1 - px) * (y2 - py) - (x2 - px) * (y1 - py)
        e1 = (x2 - px) * (y0 - py) - (x0 - px) * (y2 - py)
        e2 = (x0 - px) * (y1 - py) - (x1 - px) * (y0 - py)
        area = e0 + e1 + e2
        hit = (area != 0) & (
            ((e0 >= 0) & (e1 >= 0) & (e2 >= 0)) | ((e0 <= 0) & (e1 <= 0) & (e2 <= 0))
        )
        safe_area = torch.where(area != 0, area, torch.ones_like(area))
        z = (e0 * t[:, 0, 2] + e1 * t[:, 1, 2] + e2 * t[:, 2, 2]) / safe_area
        k0 = torch.floor(z[hit]).long() + 1  # first voxel centre above the crossing
        col = (i * ny + j)[hit]
        grid.index_put_(
            (col, k0.clamp(0, nz)), torch.ones_like(col, dtype=torch.int32), accumulate=True
        )
    inside = (torch.cumsum(grid, 1)[:, :nz] % 2) == 1
    return inside.reshape(nx, ny, nz)


def _edges(faces: np.ndarray) -> np.ndarray:
    f = faces[
        (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    ]
    return np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], 0)


def is_watertight(faces: Tensor | np.ndarray) -> bool:
    """True when every edge is shared by exactly two faces with opposite orientations.

    ``faces (F, 3)``; degenerate faces are ignored. Equivalently: each directed edge occurs
    once and its reverse occurs once (closed, manifold, consistently oriented).
    """
    e = _edges(np.asarray(torch.as_tensor(faces).cpu())).astype(np.int64)
    if len(e) == 0:
        return False
    n = int(e.max()) + 1
    key = e[:, 0] * n + e[:, 1]
    uniq, counts = np.unique(key, return_counts=True)
    if (counts != 1).any():
        return False
    return bool(np.isin(e[:, 1] * n + e[:, 0], uniq, assume_unique=False).all())


def boundary_loops(faces: Tensor | np.ndarray) -> list[list[int]]:
    """Loops of boundary half-edges (directed edges without a reverse), in face orientation."""
    e = _edges(np.asarray(torch.as_tensor(faces).cpu()))
    have = set(map(tuple, e.tolist()))
    nxt: dict[int, int] = {}
    for u, v in e.tolist():
        if (v, u) not in have:
            nxt[u] = v
    loops = []
    while nxt:
        u0, v = nxt.popitem()
        loop = [u0]
        while v != u0 and v in nxt:
            loop.append(v)
            v = nxt.pop(v)
        loops.append(loop)
    return loops


def close_holes(faces: Tensor) -> Tensor:
    """Faces with every boundary loop closed by a fan ``(v_0, v_{i+1}, v_i)`` (same orientation).

    For MANO's open wrist this adds 14 faces without new vertices (1538 -> 1552).
    ``faces (F, 3)`` -> ``(F + added, 3)`` on the same device and dtype.
    """
    new = []
    for loop in boundary_loops(faces):
        new += [(loop[0], loop[i + 1], loop[i]) for i in range(1, len(loop) - 1)]
    if not new:
        return faces
    extra = torch.tensor(new, dtype=faces.dtype, device=faces.device)
    return torch.cat([faces, extra], 0)


def check_watertight(faces: Tensor, name: str) -> Tensor:
    """Warn (``MeshWarning``) when ``faces`` is not closed; closed holes are returned filled.

    Returns the faces unchanged when watertight, else ``close_holes(faces)`` (if that makes
    the mesh watertight; otherwise the original faces, and the warning says the result is
    approximate).
    """
    if is_watertight(faces):
        return faces
    closed = close_holes(faces)
    if is_watertight(closed):
        warnings.warn(
            f"{name}: mesh is not watertight; its {len(boundary_loops(faces))} boundary loop(s) "
            "were closed by fan triangulation (e.g. MANO's open wrist)",
            MeshWarning,
            stacklevel=3,
        )
        return closed
    warnings.warn(
        f"{name}: mesh is not watertight (non-manifold or inconsistently oriented edges); "
        "inside/outside tests and volumes are approximate",
        MeshWarning,
        stacklevel=3,
    )
    return faces
