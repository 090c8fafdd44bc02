"""File access shared by the loaders: every failure names the file and the sample index.

Every bad file raises :class:`~examples.dhanet.files.DataFileError` (a ``ValueError``): a
missing one its subclass :class:`MissingFileError` (also a ``FileNotFoundError``), a data set
root without the expected folders :class:`LayoutError` (also a ``FileNotFoundError``, naming
the folder it expected). ``CorruptFileError`` is another name of ``DataFileError``. Pickles
go through the restricted unpickler of :mod:`examples.dhanet.files` (no code runs).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, UnidentifiedImageError

from examples.dhanet.files import (
    META_PICKLE,
    DataFileError,
    MissingFileError,
    PickleFormat,
    require_file,
)
from examples.dhanet.files import load_pickle as _load_pickle

__all__ = [
    "CorruptFileError",
    "DataFileError",
    "LayoutError",
    "MissingFileError",
    "atomic_write_bytes",
    "load_image",
    "load_obj",
    "load_pickle",
    "require_dir",
    "save_obj_text",
]

#: the former name of :class:`DataFileError` (kept for callers that catch it)
CorruptFileError = DataFileError


class LayoutError(DataFileError, FileNotFoundError):
    """A data set root lacks a folder of the expected layout."""


def require_dir(path: Path, dataset: str, layout: str) -> Path:
    """Return ``path`` if it is a folder, else raise :class:`LayoutError` naming it and the
    expected ``layout`` (e.g. ``'{root}/{split}/meta/%08d.pkl'``)."""
    if not path.is_dir():
        raise LayoutError(
            path,
            f"expected this folder (layout {layout}); it does not exist",
            kind=f"{dataset} folder",
        )
    return path


#: the last 12 bytes of every PNG: the empty IEND chunk and its CRC
_PNG_END = b"\x00\x00\x00\x00IEND\xaeB`\x82"


def load_image(path: Path, index: int | str) -> np.ndarray:
    """Decode an RGB image file -> ``(H, W, 3)`` uint8 (PIL's decompression-bomb limit
    applies: an image declaring more than twice ``Image.MAX_IMAGE_PIXELS`` is refused; PNG
    files are verified first, so a cut one is refused even when its pixels are complete)."""
    require_file(path, "image", index)
    try:
        with Image.open(path) as img:
            if img.format == "PNG":  # chunk CRCs and the end chunk: a cut PNG is refused
                img.verify()
                with open(path, "rb") as f:
                    f.seek(max(0, path.stat().st_size - len(_PNG_END)))
                    if f.read() != _PNG_END:
                        raise OSError("the PNG does not end with its IEND chunk (truncated)")
        with Image.open(path) as img:
            out = np.array(img.convert("RGB"))
    except (
        UnidentifiedImageError,
        OSError,
        SyntaxError,
        ValueError,
        MemoryError,
        Image.DecompressionBombError,
    ) as err:
        raise DataFileError(
            path, f"cannot be decoded ({type(err).__name__}: {err})", kind="image", sample=index
        ) from err
    if out.ndim != 3 or min(out.shape[:2]) < 1:
        raise DataFileError(path, f"empty image of shape {out.shape}", kind="image", sample=index)
    return out


def load_pickle(path: Path, index: int | str, fmt: PickleFormat = META_PICKLE) -> Any:
    """Unpickle a data file through the restricted unpickler, allowing ``fmt``'s globals
    (latin1 for Python-2 pickles such as ObMan's and HO-3D's)."""
    return _load_pickle(path, fmt, sample=index)


def load_obj(path: Path, index: int | str) -> tuple[np.ndarray, np.ndarray]:
    """Read the vertices and faces of a Wavefront OBJ (polygons fan-triangulated, texture and
    normal indices ignored, negative indices resolved) -> ``(verts (V, 3) float32, faces (F, 3)
    int64)``; non-finite coordinates, out-of-range indices or an empty mesh are errors."""
    require_file(path, "OBJ mesh", index)
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            for n, line in enumerate(f, start=1):
                if line.startswith("v "):
                    xyz = line.split()[1:4]
                    if len(xyz) != 3:
                        raise ValueError(f"line {n}: a vertex with {len(xyz)} coordinates")
                    verts.append([float(t) for t in xyz])
                elif line.startswith("f "):
                    ids = [int(t.split("/")[0]) for t in line.split()[1:]]
                    if len(ids) < 3:
                        raise ValueError(f"line {n}: a face with {len(ids)} vertices")
                    ids = [i - 1 if i > 0 else len(verts) + i for i in ids]
                    faces.extend([ids[0], ids[k], ids[k + 1]] for k in range(1, len(ids) - 1))
        v = np.asarray(verts, dtype=np.float32).reshape(-1, 3)
        fa = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    except (ValueError, IndexError, OverflowError) as err:
        raise DataFileError(path, str(err), kind="OBJ mesh", sample=index) from err
    if len(v) == 0 or len(fa) == 0 or fa.min() < 0 or fa.max() >= len(v):
        raise DataFileError(
            path,
            f"{len(v)} vertices, {len(fa)} faces (expected both > 0 with valid indices)",
            kind="OBJ mesh",
            sample=index,
        )
    if not np.isfinite(v).all():
        raise DataFileError(path, "non-finite vertex coordinates", kind="OBJ mesh", sample=index)
    return v, fa


def save_obj_text(verts: np.ndarray, faces: np.ndarray) -> bytes:
    """Serialise ``verts (V, 3)``, ``faces (F, 3)`` (0-based) as OBJ text."""
    v = np.asarray(verts, dtype=np.float64).reshape(-1)
    f = (np.asarray(faces, dtype=np.int64) + 1).reshape(-1)
    text = ("v %.6f %.6f %.6f\n" * (len(v) // 3)) % tuple(v.tolist())
    text += ("f %d %d %d\n" * (len(f) // 3)) % tuple(f.tolist())
    return text.encode()


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file in the same folder and ``os.replace``,
    so a reader never sees a partial file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
