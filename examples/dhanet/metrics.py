"""The evaluation metrics of DHANet / Hasson et al. 2019 (ObMan), batched in torch, millimetres.

* :func:`mean_joint_error`: root-relative mean 3D joint error over 21 joints (mm), no Procrustes.
* :func:`mean_vertex_error`: mean per-vertex 3D error (mm).
* :func:`chamfer_distance`: ``mean_p min_q |p - q|^2 + mean_q min_p |p - q|^2`` (mm^2), predicted
  vertices vs sampled ground-truth surface points, both directions summed as the baseline.
* :func:`max_penetration_depth`: largest distance to the object surface of a hand vertex inside
  the object (mm; 0 when none), inside by the generalised winding number, exact
  point-to-triangle distance.
* :func:`intersection_volume`: hand-object intersection volume (cm^3) on a 5 mm voxel grid;
  ``mode='solid'`` counts voxel centres inside both meshes (the true volume), ``mode='surface'``
  reproduces the baseline's under-count (object *surface* voxels whose centre is in the hand).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager

import torch
from torch import Tensor

from .geometry import check_watertight, closest_point_on_mesh, voxelize_solid, winding_number

__all__ = [
    "METRIC_THREADS",
    "chamfer_distance",
    "intersection_volume",
    "max_penetration_depth",
    "mean_joint_error",
    "mean_vertex_error",
]

#: Intra-op threads for the per-sample mesh kernels on CPU (restored after each call); None
#: keeps torch's setting. They issue many mid-sized ops, and on the shared 2-core reference
#: machine two threads were measured 5-80x slower than one (see docs/dhanet.md).
METRIC_THREADS: int | None = 1

#: Lattice offset (fraction of a voxel) so that no ray of the parity test meets a mesh edge of
#: axis-aligned or symmetric test meshes exactly.
_JITTER = (0.5 + 1e-3 * math.sqrt(2.0), 0.5 + 1e-3 * math.sqrt(3.0), 0.5 + 1e-3 * math.sqrt(5.0))


@contextmanager
def _threads(x: Tensor) -> Iterator[None]:
    """Run the block with ``METRIC_THREADS`` intra-op threads when ``x`` is on the CPU."""
    before = torch.get_num_threads()
    change = METRIC_THREADS is not None and x.device.type == "cpu" and before != METRIC_THREADS
    if change:
        torch.set_num_threads(METRIC_THREADS)
    try:
        yield
    finally:
        if change:
            torch.set_num_threads(before)


def _check_cloud(x: Tensor, name: str, n: int | None = None) -> None:
    if x.dim() != 3 or x.shape[-1] != 3 or (n is not None and x.shape[1] != n):
        want = f"(B, {n if n is not None else 'N'}, 3)"
        raise ValueError(f"{name}: expected shape {want}, got {tuple(x.shape)}")
    if not torch.isfinite(x).all():
        raise ValueError(f"{name}: expected finite values, got NaN or Inf")


def _same_batch(a: Tensor, b: Tensor, na: str, nb: str) -> None:
    if a.shape[0] != b.shape[0]:
        raise ValueError(f"{nb}: expected batch size {a.shape[0]} (as {na}), got {b.shape[0]}")


def _faces_per_sample(faces: Tensor, batch: int, n_verts: int, name: str) -> list[Tensor]:
    if faces.dim() == 2:
        faces = faces.unsqueeze(0).expand(batch, -1, -1)
    if faces.dim() != 3 or faces.shape[0] != batch or faces.shape[-1] != 3:
        raise ValueError(
            f"{name}: expected shape (F, 3) or ({batch}, F, 3), got {tuple(faces.shape)}"
        )
    if faces.numel() and (faces.min() < 0 or faces.max() >= n_verts):
        raise ValueError(
            f"{name}: expected indices in [0, {n_verts}), got [{faces.min()}, {faces.max()}]"
        )
    return list(faces.long().unbind(0))


def _checked(faces: list[Tensor], name: str) -> list[Tensor]:
    cache: dict[int, Tensor] = {}
    out = []
    for f in faces:
        key = f.data_ptr() if f.is_contiguous() else id(f)
        if key not in cache:
            cache[key] = check_watertight(f, name)
        out.append(cache[key])
    return out


def mean_joint_error(pred: Tensor, gt: Tensor) -> Tensor:
    """Root-relative mean joint error ``mean_j |(p_j - p_0) - (g_j - g_0)|`` (mm).

    ``pred, gt: (B, 21, 3)`` in manopth order (joint 0 = wrist) -> ``(B,)``.
    """
    _check_cloud(pred, "pred", 21)
    _check_cloud(gt, "gt", 21)
    _same_batch(pred, gt, "pred", "gt")
    return ((pred - pred[:, :1]) - (gt - gt[:, :1])).norm(dim=-1).mean(-1)


def mean_vertex_error(pred: Tensor, gt: Tensor) -> Tensor:
    """Mean per-vertex error ``mean_v |p_v - g_v|`` (mm, no alignment); ``(B, V, 3) -> (B,)``."""
    _check_cloud(pred, "pred")
    _check_cloud(gt, "gt", pred.shape[1])
    _same_batch(pred, gt, "pred", "gt")
    return (pred - gt).norm(dim=-1).mean(-1)


def chamfer_distance(pred_verts: Tensor, gt_points: Tensor) -> Tensor:
    """Symmetric Chamfer ``mean_p min_q |p - q|^2 + mean_q min_p |p - q|^2`` (mm^2).

    ``pred_verts (B, P, 3)``, ``gt_points (B, Q, 3)`` -> ``(B,)``; squared distances are
    computed by direct differences (``torch.cdist`` without the matrix-product expansion), so
    identical point sets give exactly 0.
    """
    _check_cloud(pred_verts, "pred_verts")
    _check_cloud(gt_points, "gt_points")
    _same_batch(pred_verts, gt_points, "pred_verts", "gt_points")
    d = torch.cdist(pred_verts, gt_points, compute_mode="donot_use_mm_for_euclid_dist")
    # min of the squares = square of the min (rounding is monotone): only the minima squared
    return d.amin(2).square().mean(1) + d.amin(1).square().mean(1)


def _bbox(verts: Tensor, faces: Tensor) -> tuple[Tensor, Tensor]:
    tri = verts[faces.reshape(-1)]
    return tri.amin(0), tri.amax(0)


def max_penetration_depth(hand_verts: Tensor, obj_verts: Tensor, obj_faces: Tensor) -> Tensor:
    """``max_{v in hand, w_obj(v) > 1/2} dist(v, obj surface)`` (mm), 0 when no vertex is inside.

    ``hand_verts (B, 778, 3)``, ``obj_verts (B, V, 3)``, ``obj_faces (F, 3)`` or ``(B, F, 3)``
    -> ``(B,)``. Inside = generalised winding number above 1/2 (robust to small defects); a
    non-watertight object gives a :class:`~examples.dhanet.geometry.MeshWarning`.
    """
    _check_cloud(hand_verts, "hand_verts")
    _check_cloud(obj_verts, "obj_verts")
    _same_batch(hand_verts, obj_verts, "hand_verts", "obj_verts")
    B = hand_verts.shape[0]
    faces = _checked(_faces_per_sample(obj_faces, B, obj_verts.shape[1], "obj_faces"), "obj_faces")
    out = hand_verts.new_zeros(B)
    with _threads(hand_verts):
        for b in range(B):
            lo, hi = _bbox(obj_verts[b], faces[b])
            p = hand_verts[b]
            cand = p[((p >= lo) & (p <= hi)).all(-1)]
            if cand.shape[0] == 0:
                continue
            inside = cand[winding_number(cand, obj_verts[b], faces[b]) > 0.5]
            if inside.shape[0]:
                inside = _deepest_candidates(inside, obj_verts[b], faces[b])
                out[b] = closest_point_on_mesh(inside, obj_verts[b], faces[b])[0].max()
    return out


def _deepest_candidates(points: Tensor, verts: Tensor, faces: Tensor) -> Tensor:
    """The points that can hold ``max_p dist(p, mesh)``: with the bounds
    ``lower(p) = min_f |p - c_f| - r_f <= dist(p) <= upper(p) = min_v |p - v|`` (triangle
    bounding spheres, mesh vertices), only points with ``upper(p) >= max_q lower(q)`` qualify."""
    tri = verts[faces]
    centre = tri.mean(1)
    radius = (tri - centre[:, None]).norm(dim=-1).amax(1)
    used = torch.unique(faces)
    mode = "donot_use_mm_for_euclid_dist"
    upper = torch.cdist(points, verts[used], compute_mode=mode).amin(1)
    lower = (torch.cdist(points, centre, compute_mode=mode) - radius).amin(1)
    return points[upper >= lower.max() * (1 - 1e-6) - 1e-6]


def _lattice(lo: Tensor, hi: Tensor, pitch: float) -> tuple[Tensor, tuple[int, int, int]] | None:
    jit = torch.tensor(_JITTER, dtype=torch.float64, device=lo.device) * pitch
    n_lo = torch.ceil((lo.double() - jit) / pitch)
    n_hi = torch.floor((hi.double() - jit) / pitch)
    shape = (n_hi - n_lo + 1).long()
    if (shape <= 0).any():
        return None
    return n_lo * pitch + jit, (int(shape[0]), int(shape[1]), int(shape[2]))


def _surface_voxels(verts: Tensor, faces: Tensor, origin: Tensor, pitch: float, shape) -> Tensor:
    """Voxels containing a point of the surface sampled at spacing ``pitch / 2`` (as trimesh's
    ``voxelize_subdivide``, used by the baseline); ``(nx, ny, nz)`` bool."""
    tri = verts[faces].double()
    edge = (tri - tri.roll(1, dims=1)).norm(dim=-1).amax()
    n = int(min(max(math.ceil(float(edge) / (pitch / 2)), 1), 64))
    i, j = torch.meshgrid(torch.arange(n + 1), torch.arange(n + 1), indexing="ij")
    keep = (i + j) <= n
    u = (i[keep] / n).to(tri)
    v = (j[keep] / n).to(tri)
    a, ab, ac = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    pts = a[:, None] + u[None, :, None] * ab[:, None] + v[None, :, None] * ac[:, None]
    idx = torch.round((pts.reshape(-1, 3) - origin.double()) / pitch).long()
    size = torch.tensor(shape, device=idx.device)
    ok = ((idx >= 0) & (idx < size)).all(-1)
    idx = idx[ok]
    grid = torch.zeros(shape, dtype=torch.bool, device=verts.device)
    grid[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    return grid


def intersection_volume(
    hand_verts: Tensor,
    hand_faces: Tensor,
    obj_verts: Tensor,
    obj_faces: Tensor,
    voxel_size_mm: float = 5.0,
    mode: str = "solid",
) -> Tensor:
    """Hand-object intersection volume ``pitch^3 * #{voxels in both}`` (cm^3).

    ``mode='solid'``: voxel centres inside the hand and inside the object (ray parity on a
    lattice of pitch ``voxel_size_mm``), converging to the true volume as the pitch shrinks.
    ``mode='surface'``: the baseline's variant, voxels touched by the object *surface* whose
    centre is inside the hand; it ignores the object's interior and under-counts.
    ``hand_verts (B, Vh, 3)``, ``hand_faces (Fh, 3)`` or ``(B, Fh, 3)``, ``obj_verts (B, Vo, 3)``,
    ``obj_faces (Fo, 3)`` or ``(B, Fo, 3)`` -> ``(B,)``. Meshes that are not watertight give a
    :class:`~examples.dhanet.geometry.MeshWarning` (boundary loops such as MANO's open wrist
    are closed by fan triangulation first).
    """
    if mode not in ("solid", "surface"):
        raise ValueError(f"mode: expected 'solid' or 'surface', got {mode!r}")
    if not (isinstance(voxel_size_mm, (int, float)) and voxel_size_mm > 0):
        raise ValueError(f"voxel_size_mm: expected a positive number, got {voxel_size_mm!r}")
    _check_cloud(hand_verts, "hand_verts")
    _check_cloud(obj_verts, "obj_verts")
    _same_batch(hand_verts, obj_verts, "hand_verts", "obj_verts")
    B = hand_verts.shape[0]
    pitch = float(voxel_size_mm)
    hf = _checked(_faces_per_sample(hand_faces, B, hand_verts.shape[1], "hand_faces"), "hand_faces")
    of = _checked(_faces_per_sample(obj_faces, B, obj_verts.shape[1], "obj_faces"), "obj_faces")
    out = hand_verts.new_zeros(B)
    with _threads(hand_verts):
        for b in range(B):
            hlo, hhi = _bbox(hand_verts[b], hf[b])
            olo, ohi = _bbox(obj_verts[b], of[b])
            pad = pitch if mode == "surface" else 0.0
            lat = _lattice(torch.maximum(hlo, olo - pad), torch.minimum(hhi, ohi + pad), pitch)
            if lat is None:
                continue
            origin, shape = lat
            in_hand = voxelize_solid(hand_verts[b], hf[b], origin, pitch, shape)
            if mode == "solid":
                in_obj = voxelize_solid(obj_verts[b], of[b], origin, pitch, shape)
            else:
                in_obj = _surface_voxels(obj_verts[b], of[b], origin, pitch, shape)
            out[b] = (in_hand & in_obj).sum() * pitch**3 / 1000.0
    return out
