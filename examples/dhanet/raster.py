"""A vectorised z-buffer triangle rasteriser with Lambert + ambient shading (torch, no OpenGL).

Camera coordinates follow OpenCV: x right, y down, z forward (metres), pinhole intrinsics
``K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]``. A camera point ``X`` projects to the pixel
coordinates ``(u, v) = (K X)[:2] / z``; the pixel in row ``i``, column ``j`` has its centre at
``(u, v) = (j, i)`` (the OpenCV convention, so ``round(u), round(v)`` is the pixel a projected
point falls in). Several meshes are rendered together by concatenating their vertices and
offsetting their faces (:func:`concat_meshes`).

Algorithm: every triangle's pixel bounding box is enumerated at once (triangles are bucketed by
box size so that a few large triangles do not pad every small one), the candidate pixels are
tested with edge functions, and the nearest fragment per pixel is found with one
``scatter_reduce(amin)`` over ``(depth bits << 32) | face id`` keys, which orders fragments by
depth and breaks ties by face id, so the output is deterministic. Shading interpolates
area-weighted vertex normals perspective-correctly and applies
``rgb = albedo * (ambient + (1 - ambient) * max(0, n . l))``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor

__all__ = ["Render", "concat_meshes", "render", "vertex_normals"]

_ArrayLike = np.ndarray | Tensor

#: Bounding-box side lengths (pixels) of the triangle buckets; larger ones get their own bucket.
_BUCKETS = (3, 5, 8, 12, 20, 32, 64)
#: Candidate pixels processed per chunk inside one bucket (bounds the peak memory).
_CHUNK_PIXELS = 1 << 21


class Render(NamedTuple):
    """Rasterised images: ``rgb (H, W, 3)`` float32 in [0, 1], ``depth (H, W)`` float32 camera
    z (``inf`` where empty), ``face_id (H, W)`` int64 (``-1`` where empty), ``mask (H, W)`` bool."""

    rgb: _ArrayLike
    depth: _ArrayLike
    face_id: _ArrayLike
    mask: _ArrayLike


def _as_tensor(x: _ArrayLike, name: str, dtype: torch.dtype, device: torch.device) -> Tensor:
    if isinstance(x, Tensor):
        return x.to(device=device, dtype=dtype)
    if isinstance(x, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(x)).to(device=device, dtype=dtype)
    raise ValueError(f"{name}: expected a numpy array or a torch tensor, got {type(x).__name__}")


def _check_shape(x: Tensor, name: str, shape: tuple[int | None, ...]) -> None:
    ok = x.ndim == len(shape) and all(
        s is None or s == d for s, d in zip(shape, x.shape, strict=False)
    )
    if not ok:
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name}: expected shape {want}, got {tuple(x.shape)}")


def concat_meshes(
    meshes: list[tuple[_ArrayLike, _ArrayLike, _ArrayLike]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Concatenate meshes ``[(verts (V_i, 3), faces (F_i, 3), colors (V_i, 3)), ...]`` into one,
    offsetting each mesh's face indices by the vertices before it; returns numpy arrays
    ``(verts (sum V_i, 3), faces (sum F_i, 3) int64, colors (sum V_i, 3))``. The face ids of a
    render of the result are ``sum_{j<i} F_j + f`` for face ``f`` of mesh ``i``."""
    if not meshes:
        raise ValueError("meshes: expected at least one (verts, faces, colors) triple, got none")
    verts, faces, colors = [], [], []
    offset = 0
    for i, (v, f, c) in enumerate(meshes):
        v = np.asarray(v.detach().cpu() if isinstance(v, Tensor) else v, dtype=np.float32)
        f = np.asarray(f.detach().cpu() if isinstance(f, Tensor) else f, dtype=np.int64)
        c = np.asarray(c.detach().cpu() if isinstance(c, Tensor) else c, dtype=np.float32)
        if v.ndim != 2 or v.shape[1] != 3 or c.shape != v.shape or f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(
                f"meshes[{i}]: expected verts (V, 3), faces (F, 3), colors (V, 3), got "
                f"{v.shape}, {f.shape}, {c.shape}"
            )
        verts.append(v)
        faces.append(f + offset)
        colors.append(c)
        offset += v.shape[0]
    return np.concatenate(verts), np.concatenate(faces), np.concatenate(colors)


def vertex_normals(verts: Tensor, faces: Tensor) -> Tensor:
    """Area-weighted vertex normals ``n_v = normalize(sum_{f ∋ v} (b - a) x (c - a))``;
    ``verts (V, 3), faces (F, 3) -> (V, 3)`` (zero for unreferenced vertices)."""
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    fn = torch.linalg.cross(b - a, c - a, dim=-1)
    vn = torch.zeros_like(verts).index_add_(0, faces.reshape(-1), fn.repeat_interleave(3, dim=0))
    return vn / vn.norm(dim=-1, keepdim=True).clamp_min(torch.finfo(verts.dtype).tiny)


def _rasterize(
    uv: Tensor, z: Tensor, faces: Tensor, height: int, width: int, near: float
) -> tuple[Tensor, Tensor]:
    """Nearest-face z-buffer: ``uv (V, 2)`` pixel coords, ``z (V,)`` depths, ``faces (F, 3)``
    -> ``(depth (H*W,), face_id (H*W,))`` with ``inf`` / ``-1`` where no triangle covers."""
    device = uv.device
    n_pix = height * width
    empty = torch.iinfo(torch.int64).max
    zbuf = torch.full((n_pix,), empty, dtype=torch.int64, device=device)

    tri_uv = uv[faces]  # (F, 3, 2)
    tri_z = z[faces]  # (F, 3)
    lo = tri_uv.amin(dim=1)
    hi = tri_uv.amax(dim=1)
    x0 = torch.ceil(lo[:, 0]).clamp(0, width - 1)
    y0 = torch.ceil(lo[:, 1]).clamp(0, height - 1)
    x1 = torch.floor(hi[:, 0]).clamp(-1, width - 1)
    y1 = torch.floor(hi[:, 1]).clamp(-1, height - 1)
    # Signed doubled area; degenerate, behind-the-near-plane and off-screen triangles are culled.
    e1 = tri_uv[:, 1] - tri_uv[:, 0]
    e2 = tri_uv[:, 2] - tri_uv[:, 0]
    area = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    keep = (
        (tri_z.amin(dim=1) > near)
        & (area.abs() > 1e-12)
        & (x1 >= x0)
        & (y1 >= y0)
        & torch.isfinite(tri_uv).all(dim=2).all(dim=1)
    )
    face_idx = torch.nonzero(keep).squeeze(1)
    if face_idx.numel() == 0:
        return torch.full((n_pix,), float("inf"), device=device), torch.full(
            (n_pix,), -1, dtype=torch.int64, device=device
        )
    bw = (x1 - x0 + 1)[face_idx].long()
    bh = (y1 - y0 + 1)[face_idx].long()
    side = torch.maximum(bw, bh)
    bucket_of = torch.bucketize(side, torch.tensor(_BUCKETS, device=device))
    inv_z = 1.0 / tri_z  # perspective-correct depth: 1/z is affine in screen space

    for b in range(len(_BUCKETS) + 1):
        sel = face_idx[bucket_of == b]
        if sel.numel() == 0:
            continue
        sw = int(bw[bucket_of == b].max())
        sh = int(bh[bucket_of == b].max())
        per_face = sw * sh
        chunk = max(1, _CHUNK_PIXELS // per_face)
        oy, ox = torch.meshgrid(
            torch.arange(sh, device=device), torch.arange(sw, device=device), indexing="ij"
        )
        ox = ox.reshape(1, -1).to(uv.dtype)
        oy = oy.reshape(1, -1).to(uv.dtype)
        for start in range(0, sel.numel(), chunk):
            f = sel[start : start + chunk]
            px = x0[f, None] + ox  # (f, S)
            py = y0[f, None] + oy
            t = tri_uv[f]
            ax, ay = t[:, 0, 0, None], t[:, 0, 1, None]
            bx, by = t[:, 1, 0, None], t[:, 1, 1, None]
            cx, cy = t[:, 2, 0, None], t[:, 2, 1, None]
            ar = area[f, None]
            w0 = ((bx - px) * (cy - py) - (by - py) * (cx - px)) / ar
            w1 = ((cx - px) * (ay - py) - (cy - py) * (ax - px)) / ar
            w2 = 1.0 - w0 - w1
            inside = (w0 >= 0) & (w1 >= 0) & (w2 >= 0) & (px <= x1[f, None]) & (py <= y1[f, None])
            iz = inv_z[f]
            depth = 1.0 / (w0 * iz[:, 0, None] + w1 * iz[:, 1, None] + w2 * iz[:, 2, None])
            inside &= depth > near
            pix = (py.long() * width + px.long())[inside]
            dbits = depth[inside].to(torch.float32).view(torch.int32).to(torch.int64)
            fid = f[:, None].expand_as(px)[inside]
            key = (dbits << 32) | fid
            zbuf.scatter_reduce_(0, pix, key, reduce="amin")

    hit = zbuf != empty
    face_id = torch.where(hit, zbuf & 0xFFFFFFFF, torch.full_like(zbuf, -1))
    dbits = (zbuf >> 32).to(torch.int32)
    depth = torch.where(hit, dbits.view(torch.float32), torch.tensor(float("inf"), device=device))
    return depth, face_id


def render(
    verts_cam: _ArrayLike,
    faces: _ArrayLike,
    vertex_colors: _ArrayLike,
    K: _ArrayLike,
    image_size: tuple[int, int] = (256, 256),
    background: _ArrayLike | None = None,
    light_dir: tuple[float, float, float] = (0.3, -0.6, -1.0),
    ambient: float = 0.35,
    near: float = 1e-3,
) -> Render:
    """Render a triangle mesh seen by a pinhole camera with a z-buffer and Lambert shading.

    ``rgb = albedo * (ambient + (1 - ambient) * max(0, n . l))`` where ``n`` is the
    perspective-correct interpolated vertex normal turned towards the camera and ``l`` the unit
    ``light_dir`` (from the surface towards the light, camera axes; the default light is above
    and to the right of the camera).

    Args:
        verts_cam: ``(V, 3)`` vertices in camera coordinates (OpenCV axes, z forward).
        faces: ``(F, 3)`` vertex indices (int).
        vertex_colors: ``(V, 3)`` albedo in [0, 1], interpolated across faces.
        K: ``(3, 3)`` pinhole intrinsics.
        image_size: ``(H, W)``.
        background: ``None`` (black) or ``(H, W, 3)`` float in [0, 1].
        light_dir: direction towards the light, camera coordinates (normalised here).
        ambient: ambient fraction in [0, 1].
        near: triangles with a vertex at ``z <= near`` are culled.

    Returns:
        :class:`Render` with ``rgb (H, W, 3)`` float32, ``depth (H, W)`` float32,
        ``face_id (H, W)`` int64, ``mask (H, W)`` bool; numpy arrays when ``verts_cam`` is a
        numpy array, else tensors on its device.
    """
    as_numpy = not isinstance(verts_cam, Tensor)
    device = verts_cam.device if isinstance(verts_cam, Tensor) else torch.device("cpu")
    if (
        len(image_size) != 2
        or any(int(s) != s for s in image_size)
        or min(int(s) for s in image_size) < 1
    ):
        raise ValueError(f"image_size: expected (H, W) positive integers, got {image_size}")
    height, width = int(image_size[0]), int(image_size[1])
    if not 0.0 <= ambient <= 1.0:
        raise ValueError(f"ambient: expected a value in [0, 1], got {ambient}")
    v = _as_tensor(verts_cam, "verts_cam", torch.float32, device)
    f = _as_tensor(faces, "faces", torch.int64, device)
    col = _as_tensor(vertex_colors, "vertex_colors", torch.float32, device)
    Kt = _as_tensor(K, "K", torch.float32, device)
    _check_shape(v, "verts_cam", (None, 3))
    _check_shape(f, "faces", (None, 3))
    _check_shape(col, "vertex_colors", (v.shape[0], 3))
    _check_shape(Kt, "K", (3, 3))
    if f.numel() and (int(f.min()) < 0 or int(f.max()) >= v.shape[0]):
        raise ValueError(
            f"faces: expected indices in [0, {v.shape[0]}), got range "
            f"[{int(f.min())}, {int(f.max())}]"
        )
    if not torch.isfinite(v).all():
        raise ValueError("verts_cam: expected finite coordinates, got NaN or Inf")
    if background is None:
        bg = torch.zeros(height, width, 3, device=device)
    else:
        bg = _as_tensor(background, "background", torch.float32, device)
        _check_shape(bg, "background", (height, width, 3))

    zc = v[:, 2]
    safe_z = torch.where(zc > near, zc, torch.ones_like(zc))
    proj = v @ Kt.T
    uv = proj[:, :2] / safe_z[:, None]
    uv = torch.where((zc > near)[:, None], uv, torch.full_like(uv, float("nan")))
    if f.shape[0] == 0:
        depth = torch.full((height * width,), float("inf"), device=device)
        face_id = torch.full((height * width,), -1, dtype=torch.int64, device=device)
    else:
        depth, face_id = _rasterize(uv.nan_to_num(nan=-1e9), zc, f, height, width, near)
    mask = face_id >= 0
    rgb = bg.reshape(-1, 3).clone()
    if mask.any():
        pix = torch.nonzero(mask).squeeze(1)
        fid = face_id[pix]
        tri = f[fid]  # (P, 3)
        py = (pix // width).to(torch.float32)
        px = (pix % width).to(torch.float32)
        t = uv[tri]  # (P, 3, 2)
        ab = t[:, 1] - t[:, 0]
        ac = t[:, 2] - t[:, 0]
        ar = ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0]
        w1 = ((px - t[:, 0, 0]) * ac[:, 1] - (py - t[:, 0, 1]) * ac[:, 0]) / ar
        w2 = (ab[:, 0] * (py - t[:, 0, 1]) - ab[:, 1] * (px - t[:, 0, 0])) / ar
        w = torch.stack([1.0 - w1 - w2, w1, w2], dim=1).clamp_min(0)
        w = w / zc[tri]  # perspective-correct weights
        w = w / w.sum(dim=1, keepdim=True)
        albedo = (col[tri] * w[..., None]).sum(dim=1)
        vn = vertex_normals(v, f)
        n = (vn[tri] * w[..., None]).sum(dim=1)
        n = n / n.norm(dim=1, keepdim=True).clamp_min(1e-12)
        # Turn normals towards the camera (the view ray of the pixel points away from it).
        ray = torch.stack([px - Kt[0, 2], py - Kt[1, 2], Kt[0, 0].expand_as(px)], dim=1)
        n = torch.where(((n * ray).sum(dim=1) > 0)[:, None], -n, n)
        light = torch.tensor(light_dir, dtype=torch.float32, device=device)
        light = light / light.norm().clamp_min(1e-12)
        lambert = (n @ light).clamp_min(0.0)
        shade = ambient + (1.0 - ambient) * lambert
        rgb[pix] = (albedo * shade[:, None]).clamp(0.0, 1.0)
    out = Render(
        rgb=rgb.reshape(height, width, 3),
        depth=depth.reshape(height, width),
        face_id=face_id.reshape(height, width),
        mask=mask.reshape(height, width),
    )
    if as_numpy:
        return Render(*(t.cpu().numpy() for t in out))
    return out
