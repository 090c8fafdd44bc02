"""``python -m examples.dhanet visualize`` writes a valid PNG on tiny checkpoints."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

import hypergeo
from examples.dhanet.__main__ import main
from examples.dhanet.models.checkpoint import save_checkpoint
from examples.dhanet.models.dhanet import DHANet, DHANetConfig
from examples.dhanet.visualize import tangent_pca

pytestmark = pytest.mark.usefixtures("one_thread")
PIL = pytest.importorskip("PIL")


def _checkpoint(path: Path, variant: str) -> Path:
    torch.manual_seed(0)
    cfg = DHANetConfig(variant=variant, width=8, k=4)
    save_checkpoint(
        path,
        {
            "model_config": cfg.as_dict(),
            "model": DHANet(cfg).state_dict(),
            "train": {"image_size": 64},
        },
    )
    return path


def test_visualize_writes_a_png_with_a_row_per_checkpoint(tmp_path: Path) -> None:
    from PIL import Image

    img = tmp_path / "frame.png"
    Image.fromarray((np.random.default_rng(0).random((80, 96, 3)) * 255).astype("uint8")).save(img)
    h = _checkpoint(tmp_path / "h.pt", "dhgc-ihgc-h")
    eu = _checkpoint(tmp_path / "eu.pt", "dhgc-eu")
    out = tmp_path / "vis" / "features.png"
    res = main(
        [
            "visualize",
            "--checkpoint",
            str(h),
            "--checkpoint",
            str(eu),
            "--image",
            str(img),
            "--out",
            str(out),
        ]
    )
    assert res["rows"] == 2 and Path(res["png"]) == out
    with Image.open(out) as im:
        im.verify()
    with Image.open(out) as im:
        assert im.format == "PNG" and im.size == (3 * 360, 2 * 360)
        px = np.asarray(im.convert("RGB"))
    assert (px[:360, 360:720] != 255).any() and (px[360:, 360:720] != 255).any()  # points drawn
    base = _checkpoint(tmp_path / "base.pt", "baseline")
    with pytest.raises(ValueError, match="no DHGC layers"):
        main(["visualize", "--checkpoint", str(base), "--image", str(img), "--out", str(out)])


def test_tangent_pca_keeps_distances_to_the_midpoint_in_the_principal_plane() -> None:
    ball = hypergeo.PoincareBall(c=0.7)
    g = torch.Generator().manual_seed(0)
    # points of a 2-d geodesic plane through the origin, embedded in 5-d: kept isometrically
    u = torch.randn(30, 2, generator=g, dtype=torch.float64)
    basis = torch.linalg.qr(torch.randn(5, 2, generator=g, dtype=torch.float64)).Q
    x = ball.expmap0(u @ basis.T)
    y = tangent_pca(x, ball)
    assert y.shape == (30, 2) and float(y.norm(dim=-1).max()) < 1 / 0.7**0.5
    mid = ball.double().einstein_midpoint(x, dim=0)
    d_before = ball.dist(mid.expand_as(x), x)
    d_after = ball.dist(torch.zeros_like(y), y)
    torch.testing.assert_close(d_after, d_before, rtol=1e-8, atol=1e-10)
    flat = tangent_pca(u @ basis.T, hypergeo.Euclidean())
    E = hypergeo.Euclidean()
    torch.testing.assert_close(E.cdist(flat, flat), E.cdist(u, u), rtol=1e-8, atol=1e-8)
