"""Mesh faces to a padded, masked neighbour list (a fixed graph for :class:`DHGC`)."""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["faces_to_neighbours"]


def faces_to_neighbours(
    faces: Tensor, num_vertices: int | None = None, include_self: bool = True
) -> tuple[Tensor, Tensor]:
    r"""1-ring neighbourhoods of a triangle mesh as a padded index list and a mask.

    ``N(i) = {i} U {j : (i, j) is an edge of a face}`` (without ``i`` if not
    ``include_self``), padded to the largest valence: padding entries repeat index ``i`` and
    are ``False`` in the mask, so :func:`neighbour_midpoint` ignores them. Neighbours are
    sorted by index (``i`` first when included). A vertex in no face has only itself (or an
    all-``False`` row without ``include_self``).

    Args:
        faces: ``(F, 3)`` integer vertex indices.
        num_vertices: ``N``; default ``faces.max() + 1``.
        include_self: put ``i`` in its own neighbourhood (as the dynamic kNN does). Default
            ``True``.

    Returns:
        ``idx (N, K)`` int64 and ``mask (N, K)`` bool, on ``faces``'s device.
    """
    if (
        not isinstance(faces, Tensor)
        or faces.dim() != 2
        or faces.shape[1] != 3
        or faces.is_floating_point()
        or faces.dtype == torch.bool
    ):
        got = (
            f"shape {tuple(faces.shape)}, dtype {faces.dtype}"
            if isinstance(faces, Tensor)
            else type(faces).__name__
        )
        raise ValueError(f"faces must be an integer tensor of shape (F, 3), got {got}")
    faces = faces.to(torch.int64)
    n_min = int(faces.max()) + 1 if faces.numel() else 0
    if faces.numel() and int(faces.min()) < 0:
        raise ValueError(f"faces must hold vertex indices >= 0, got min {int(faces.min())}")
    if num_vertices is None:
        num_vertices = n_min
    if (
        isinstance(num_vertices, bool)
        or not isinstance(num_vertices, int)
        or num_vertices < max(n_min, 1)
    ):
        raise ValueError(
            f"num_vertices must be an integer >= max(faces) + 1 = {max(n_min, 1)}, got "
            f"{num_vertices!r}"
        )
    device = faces.device
    src = faces[:, [0, 1, 2, 1, 2, 0]].reshape(-1)
    dst = faces[:, [1, 2, 0, 0, 1, 2]].reshape(-1)
    if include_self:
        ar = torch.arange(num_vertices, device=device)
        src, dst = torch.cat([ar, src]), torch.cat([ar, dst])
    # unique (src, dst) pairs, sorted by src then dst; self first since dst = src sorts among
    # the others: put it first explicitly with a key that ranks j == i lowest.
    key = src * num_vertices + dst
    key = torch.unique(key)
    src, dst = key // num_vertices, key % num_vertices
    rank = torch.where(dst == src, torch.zeros_like(dst), dst + 1)
    order = torch.argsort(src * (num_vertices + 1) + rank)
    src, dst = src[order], dst[order]
    counts = torch.bincount(src, minlength=num_vertices)
    width = max(int(counts.max()) if counts.numel() else 0, 1)
    starts = torch.cumsum(counts, 0) - counts
    slot = torch.arange(src.numel(), device=device) - starts[src]
    idx = torch.arange(num_vertices, device=device).unsqueeze(1).repeat(1, width)
    mask = torch.zeros(num_vertices, width, dtype=torch.bool, device=device)
    idx[src, slot] = dst
    mask[src, slot] = True
    return idx, mask
