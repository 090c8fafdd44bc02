"""``python -m examples.dhanet demo --checkpoint PATH --image PATH``: one image to meshes.

The image is centre-cropped to a square and resized to the network input; the model
predicts hand-root-relative meshes (mm), written as ``hand.obj`` and ``object.obj``. The
picture places them in a pinhole camera with ObMan's intrinsics (f = 480 px, c = 128 px at
256 px, scaled to the crop) and the wrist at ``--root`` (metres, camera frame): the network
predicts root-relative geometry only, so the absolute position is an assumption of the demo.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .evaluate import render_sample, write_obj
from .models.checkpoint import model_from_checkpoint
from .train import prepare_image


def load_image(path: str | Path, size: int = 256) -> np.ndarray:
    """RGB image as float32 ``(size, size, 3)`` in [0, 1], centre-cropped to a square; a
    missing or undecodable file raises :class:`~examples.dhanet.files.DataFileError`."""
    from PIL import Image

    from .data.io import load_image as read_image

    img = Image.fromarray(read_image(Path(path), "demo"))  # DataFileError naming the file
    w, h = img.size
    s = min(w, h)
    img = img.crop(((w - s) // 2, (h - s) // 2, (w - s) // 2 + s, (h - s) // 2 + s))
    img = img.resize((size, size), Image.BILINEAR)
    return np.asarray(img, dtype=np.float32) / 255.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of the ``demo`` command."""
    parser.add_argument("--checkpoint", required=True)
    parser.add_argument("--image", required=True)
    parser.add_argument("--out", default="runs/demo", help="folder for the meshes and PNG")
    parser.add_argument(
        "--root",
        default="0,0,0.55",
        help="assumed wrist position x,y,z in metres (camera frame, OpenCV)",
    )
    parser.add_argument("--device", default=None)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Entry point of ``python -m examples.dhanet demo``."""
    device = torch.device(args.device or ("cuda" if torch.cuda.is_available() else "cpu"))
    model, state = model_from_checkpoint(args.checkpoint, device)
    image_size = int(state.get("train", {}).get("image_size", 256))
    rgb = load_image(args.image, 256)
    image = torch.from_numpy(rgb - 0.5).permute(2, 0, 1).unsqueeze(0).to(device)
    with torch.no_grad():
        out = model(prepare_image(image, image_size))
    root = [float(v) for v in args.root.split(",")]
    if len(root) != 3 or root[2] <= 0:
        raise ValueError(f"root: expected x,y,z with z > 0 (metres), got {args.root!r}")
    K = torch.tensor([[480.0, 0.0, 128.0], [0.0, 480.0, 128.0], [0.0, 0.0, 1.0]])
    batch = {"image": image.cpu(), "K": K[None], "root_joint_cam": torch.tensor([root]) * 1000}
    folder = Path(args.out)
    hand_faces = model.hand_faces.cpu().numpy()
    obj_faces = model.obj_faces.cpu().numpy()
    stem = Path(args.image).stem
    meshes = [folder / f"{stem}_hand.obj", folder / f"{stem}_object.obj"]
    write_obj(meshes[0], out.hand_verts[0].cpu().numpy(), hand_faces)
    write_obj(meshes[1], out.obj_verts[0].cpu().numpy(), obj_faces)
    png = render_sample(folder / f"{stem}.png", batch, out, 0, hand_faces, obj_faces)
    if png is None:
        raise ValueError(
            f"root: the meshes reach behind the camera at root={args.root}; pass a larger z"
        )
    print(f"meshes: {meshes[0]}, {meshes[1]}\npicture: {png}")
    return {"meshes": [str(m) for m in meshes], "png": str(png)}
