"""Pictures of 2-d embeddings: the Poincaré disk with geodesic edges, and the plane (PIL)."""

from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor

import hypergeo

#: viridis at 6 stops (dark blue -> yellow), interpolated linearly for depth colours
_VIRIDIS = torch.tensor(
    [[68, 1, 84], [65, 68, 135], [42, 120, 142], [34, 168, 132], [122, 209, 81], [253, 231, 37]],
    dtype=torch.float32,
)


def depth_colours(depth: Tensor) -> list[tuple[int, int, int]]:
    """One RGB colour per node from its depth (root dark blue, deepest yellow)."""
    t = depth.float() / max(int(depth.max()), 1) * (len(_VIRIDIS) - 1)
    lo = t.floor().long().clamp(max=len(_VIRIDIS) - 2)
    f = (t - lo).unsqueeze(1)
    rgb = _VIRIDIS[lo] * (1 - f) + _VIRIDIS[lo + 1] * f
    return [tuple(int(v) for v in row) for row in rgb.round().tolist()]


def geodesic_arcs(x: Tensor, y: Tensor, c: float, steps: int = 24) -> Tensor:
    """Points ``(E, steps, 2)`` along the ball's geodesics ``x (+) (t (x) (-x (+) y))``."""
    t = torch.linspace(0, 1, steps, dtype=x.dtype)[None, :, None]
    w = hypergeo.poincare.mobius_add(-x, y, c=c)[:, None]
    return hypergeo.poincare.mobius_add(
        x[:, None].expand(-1, steps, -1),
        hypergeo.poincare.mobius_scalar_mul(t, w.expand(-1, steps, -1), c=c),
        c=c,
    )


def _panel(
    points: Tensor,
    edges: Tensor,
    colours: list[tuple[int, int, int]],
    title: str,
    size: int,
    curvature: float | None,
):
    from PIL import Image, ImageDraw

    img = Image.new("RGB", (size, size), "white")
    draw = ImageDraw.Draw(img)
    margin, half = 20, size / 2
    if curvature is not None:  # the disk: radius 1/sqrt(c) -> the panel's circle
        scale = (half - margin) * curvature**0.5
        centre = torch.zeros(2)
        draw.ellipse([margin, margin, size - margin, size - margin], outline=(90, 90, 90), width=2)
        p = points.double()
        lines = geodesic_arcs(p[edges[0]], p[edges[1]], curvature).float()
    else:  # the plane: fit the bounding box
        centre = (points.amax(0) + points.amin(0)) / 2
        scale = (half - margin) / max(float((points - centre).abs().max()), 1e-12)
        lines = torch.stack([points[edges[0]], points[edges[1]]], 1)

    def px(v: Tensor) -> list[tuple[float, float]]:
        q = (v - centre) * scale
        return [(half + float(a), half - float(b)) for a, b in q.tolist()]

    for e in range(edges.shape[1]):
        draw.line(px(lines[e]), fill=tuple(int(0.5 * v + 127) for v in colours[int(edges[1, e])]))
    r = max(1.5, size / 400)
    for (a, b), col in zip(px(points.float()), colours, strict=True):
        draw.ellipse([a - r, b - r, a + r, b + r], fill=col)
    draw.text((8, 4), title, fill=(0, 0, 0))
    return img


def save_embedding_png(
    path: str | Path,
    panels: list[tuple[Tensor, str, float | None]],
    edges: Tensor,
    depth: Tensor,
    size: int = 520,
) -> Path:
    """One PNG with a panel per ``(points (N, 2), title, curvature or None for the plane)``;
    tree ``edges (2, E)`` drawn as geodesics (disk) or segments (plane), colour = depth."""
    from PIL import Image

    colours = depth_colours(depth)
    imgs = [_panel(p.detach().cpu(), edges, colours, t, size, c) for p, t, c in panels]
    out = Image.new("RGB", (size * len(imgs), size), "white")
    for i, im in enumerate(imgs):
        out.paste(im, (i * size, 0))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    out.save(path)
    return path
