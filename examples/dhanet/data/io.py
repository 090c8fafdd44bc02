"""File access shared by the loaders: every failure names the file and the sample index.

A missing file raises :class:`MissingFileError` (a ``FileNotFoundError``), an unreadable one
:class:`CorruptFileError` (a ``ValueError``), a data set root without the expected folders
:class:`LayoutError` (a ``FileNotFoundError`` naming the folder it expected).
"""

from __future__ import annotations

import os
import pickle
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, UnidentifiedImageError

__all__ = [
    "CorruptFileError",
    "LayoutError",
    "MissingFileError",
    "atomic_write_bytes",
    "load_image",
    "load_obj",
    "load_pickle",
    "require_dir",
    "save_obj_text",
]


class MissingFileError(FileNotFoundError):
    """A file a sample needs does not exist."""


class CorruptFileError(ValueError):
    """A file exists but cannot be parsed."""


class LayoutError(FileNotFoundError):
    """A data set root lacks a folder of the expected layout."""


def require_dir(path: Path, dataset: str, layout: str) -> Path:
    """Return ``path`` if it is a folder, else raise :class:`LayoutError` naming it and the
    expected ``layout`` (e.g. ``'{root}/{split}/meta/%08d.pkl'``)."""
    if not path.is_dir():
        raise LayoutError(f"{dataset}: expected folder {path} (layout {layout}); it does not exist")
    return path


def _missing(path: Path, index: int | str) -> MissingFileError:
    return MissingFileError(f"sample {index}: missing file {path}")


def load_image(path: Path, index: int | str) -> np.ndarray:
    """Decode an RGB image file -> ``(H, W, 3)`` uint8."""
    if not path.is_file():
        raise _missing(path, index)
    try:
        with Image.open(path) as img:
            return np.array(img.convert("RGB"))
    except (UnidentifiedImageError, OSError, SyntaxError) as err:
        raise CorruptFileError(f"sample {index}: corrupt image file {path}: {err}") from err


def load_pickle(path: Path, index: int | str) -> Any:
    """Unpickle a file (latin1 for Python-2 pickles such as ObMan's and HO-3D's)."""
    if not path.is_file():
        raise _missing(path, index)
    try:
        with open(path, "rb") as f:
            return pickle.load(f, encoding="latin1")
    except (
        pickle.UnpicklingError,
        EOFError,
        AttributeError,
        ImportError,
        ValueError,
        IndexError,
        TypeError,
    ) as err:
        raise CorruptFileError(f"sample {index}: corrupt pickle file {path}: {err}") from err


def load_obj(path: Path, index: int | str) -> tuple[np.ndarray, np.ndarray]:
    """Read the vertices and faces of a Wavefront OBJ (polygons fan-triangulated, texture and
    normal indices ignored, negative indices resolved) -> ``(verts (V, 3) float32, faces (F, 3)
    int64)``."""
    if not path.is_file():
        raise _missing(path, index)
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith("v "):
                    verts.append([float(t) for t in line.split()[1:4]])
                elif line.startswith("f "):
                    ids = [int(t.split("/")[0]) for t in line.split()[1:]]
                    ids = [i - 1 if i > 0 else len(verts) + i for i in ids]
                    faces.extend([ids[0], ids[k], ids[k + 1]] for k in range(1, len(ids) - 1))
        v = np.asarray(verts, dtype=np.float32).reshape(-1, 3)
        fa = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    except (ValueError, IndexError) as err:
        raise CorruptFileError(f"sample {index}: corrupt OBJ file {path}: {err}") from err
    if len(v) == 0 or len(fa) == 0 or fa.min() < 0 or fa.max() >= len(v):
        raise CorruptFileError(
            f"sample {index}: corrupt OBJ file {path}: {len(v)} vertices, {len(fa)} faces"
            " (expected both > 0 with valid indices)"
        )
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
