"""Data pipeline speed: rasteriser, whole scenes, loaders; ratios against baselines in-process.

Run: ``python -m pytest benchmarks/bench_data.py --benchmark-enable -q -s``. The rasteriser is
timed on a typical generated scene (bundled hand + object, 256 x 256) against a per-triangle
loop rasteriser (numpy over each triangle's bounding box, the obvious implementation);
scene generation (grasp + render + encode + write) gives scenes/s; the ObMan loader on the
generated set gives samples/s with and without augmentation. Printed lines are the numbers
the docs quote (one run of a shared 2-core machine: take the ratios, not the absolute times).
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from examples.dhanet.data import AugmentConfig, SyntheticDataset
from examples.dhanet.generate import _WORKER, _init_worker, _make_and_write, make_scene
from examples.dhanet.raster import concat_meshes, render

MEDIANS: dict[str, float] = {}


def _loop_rasterize(
    verts: np.ndarray, faces: np.ndarray, K: np.ndarray, h: int, w: int
) -> tuple[np.ndarray, np.ndarray]:
    """Baseline z-buffer: one numpy pass per triangle over its bounding box."""
    uvz = verts @ K.T
    uv = uvz[:, :2] / uvz[:, 2:3]
    depth = np.full((h, w), np.inf)
    fid = np.full((h, w), -1)
    for f, (a, b, c) in enumerate(faces):
        t = uv[[a, b, c]]
        x0, y0 = np.maximum(np.ceil(t.min(0)), 0).astype(int)
        x1, y1 = np.minimum(np.floor(t.max(0)), [w - 1, h - 1]).astype(int)
        if x1 < x0 or y1 < y0:
            continue
        yy, xx = np.mgrid[y0 : y1 + 1, x0 : x1 + 1]
        area = (t[1, 0] - t[0, 0]) * (t[2, 1] - t[0, 1]) - (t[1, 1] - t[0, 1]) * (t[2, 0] - t[0, 0])
        if abs(area) < 1e-12:
            continue
        w0 = ((t[1, 0] - xx) * (t[2, 1] - yy) - (t[1, 1] - yy) * (t[2, 0] - xx)) / area
        w1 = ((t[2, 0] - xx) * (t[0, 1] - yy) - (t[2, 1] - yy) * (t[0, 0] - xx)) / area
        w2 = 1 - w0 - w1
        ins = (w0 >= 0) & (w1 >= 0) & (w2 >= 0)
        z = 1 / (w0 / verts[a, 2] + w1 / verts[b, 2] + w2 / verts[c, 2])
        sub_d, sub_f = depth[y0 : y1 + 1, x0 : x1 + 1], fid[y0 : y1 + 1, x0 : x1 + 1]
        closer = ins & (z < sub_d)
        sub_d[closer], sub_f[closer] = z[closer], f
    return depth, fid


@pytest.fixture(scope="module")
def scene_mesh() -> dict[str, Any]:
    torch.set_num_threads(1)
    _init_worker()
    rng = np.random.default_rng(0)
    s = make_scene(_WORKER["layer"], _WORKER["components"], rng)
    root = Path(tempfile.mkdtemp(prefix="bench_data_"))
    for i in range(24):
        _make_and_write((str(root), "train", i, 0, 256))
    # Rebuild the scene's camera-space mesh from its meta (OpenGL -> OpenCV).
    E = np.diag([1.0, -1.0, -1.0])
    hand = s.meta["verts_3d"] @ E.T
    T = s.meta["affine_transform"]
    obj = (np.c_[s.obj_verts, np.ones(len(s.obj_verts))] @ T.T)[:, :3] @ E.T
    v, f, c = concat_meshes(
        [
            (hand, _WORKER["layer"].faces.numpy(), np.full((778, 3), 0.8)),
            (obj, s.obj_faces, np.full((len(obj), 3), 0.5)),
        ]
    )
    return {"verts": v, "faces": f, "colors": c, "K": s.meta["cam_intr"], "root": root}


def _record(name: str, benchmark: Any) -> None:
    MEDIANS[name] = benchmark.stats.stats.median


def test_render_vectorised(benchmark: Any, scene_mesh: dict[str, Any]) -> None:
    m = scene_mesh
    out = benchmark(render, m["verts"], m["faces"], m["colors"], m["K"], (256, 256))
    assert out.mask.sum() > 1000
    _record("render", benchmark)


def test_render_loop_baseline(benchmark: Any, scene_mesh: dict[str, Any]) -> None:
    m = scene_mesh
    benchmark.pedantic(
        _loop_rasterize, args=(m["verts"], m["faces"], m["K"], 256, 256), rounds=3, iterations=1
    )
    ref = _loop_rasterize(m["verts"], m["faces"], m["K"], 256, 256)[1]
    ours = render(m["verts"], m["faces"], m["colors"], m["K"], (256, 256)).face_id
    assert ((ref >= 0) == (ours >= 0)).mean() > 0.999
    _record("render_loop", benchmark)


def test_scene_generation(benchmark: Any, scene_mesh: dict[str, Any]) -> None:
    out = Path(tempfile.mkdtemp(prefix="bench_gen_"))
    counter = iter(range(10**6))
    benchmark.pedantic(
        lambda: _make_and_write((str(out), "train", next(counter), 1, 256)), rounds=20, iterations=1
    )
    _record("scene", benchmark)


@pytest.mark.parametrize("augment", [False, True])
def test_loader(benchmark: Any, scene_mesh: dict[str, Any], augment: bool) -> None:
    ds = SyntheticDataset(scene_mesh["root"], "train", augment=AugmentConfig() if augment else None)
    counter = iter(range(10**6))
    benchmark.pedantic(lambda: ds[next(counter) % len(ds)], rounds=24, iterations=1)
    _record(f"loader_aug={augment}", benchmark)


def test_dataloader_two_workers(benchmark: Any, scene_mesh: dict[str, Any]) -> None:
    from torch.utils.data import DataLoader

    from examples.dhanet.data import collate

    ds = SyntheticDataset(scene_mesh["root"], "train", augment=AugmentConfig())

    loader = DataLoader(
        ds, batch_size=8, num_workers=2, collate_fn=collate, persistent_workers=True
    )

    def epoch() -> int:
        return sum(b["image"].shape[0] for b in loader)

    epoch()  # start the workers

    assert benchmark.pedantic(epoch, rounds=3, iterations=1) == len(ds)
    MEDIANS["dataloader"] = benchmark.stats.stats.median / len(ds)


def test_report() -> None:
    if not MEDIANS:
        pytest.skip("run with --benchmark-enable: no timings were recorded")
    r = MEDIANS
    print()
    print(
        f"render 256x256 (median): {r['render'] * 1e3:.1f} ms; loop baseline "
        f"{r['render_loop'] * 1e3:.1f} ms; speed-up {r['render_loop'] / r['render']:.1f}x"
    )
    print(f"scene generation (1 process): {1 / r['scene']:.1f} scenes/s")
    print(
        f"loader: {1 / r['loader_aug=False']:.0f} samples/s plain, "
        f"{1 / r['loader_aug=True']:.0f} samples/s augmented (1 process)"
    )
    print(
        f"DataLoader, 2 persistent workers, augmented, batch 8: {1 / r['dataloader']:.0f} samples/s"
    )
