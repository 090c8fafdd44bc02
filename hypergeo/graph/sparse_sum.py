r"""Sparse sums ``out = A @ values`` whose backward reuses a cached transpose.

A matrix ``A: (R, C)`` is given by its entries in a fixed *entry order* (the order of a PyG
edge list, or the row-major order of dense neighbour lists): ``rows[e]``, ``cols[e]`` and,
per call, ``vals[e]`` (``None``: all ones). :class:`CSRSum` keeps the CSR patterns of ``A``
and of ``A^T`` (the stable sort of the entries by row, resp. by column, their row pointers
and column indices), each built at its first use and then reused, so a graph kept across
steps (a layer's ``cached=True``) sorts its entries once for the forward and once for the
backward, while autograd's own backward of ``sparse_csr @ dense`` re-sorts ``A^T`` on every
call.

The autograd Function computes ``out = A @ dense`` and

- ``grad_dense = A^T @ g``, one sparse product with the transposed pattern, itself a call of
  the same Function (so ``create_graph=True`` gives a differentiable backward: double
  backward uses ``A`` again);
- ``grad_vals[e] = <g[rows[e]], dense[cols[e]]>`` (per-entry gathers, eager ops), for values
  that require grad.

CPU only, float32 / float64: the CSR kernel sums repeated and unsorted columns of a row, which
the patterns may hold (sorted rows are not required).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import torch
from torch import Tensor

__all__ = ["CSRSum", "group_order", "group_rows"]

# (perm or None, crow (R + 1,), col (nnz,)): pattern entry i is entry perm[i] of the entry order
Pattern = tuple[Tensor | None, Tensor, Tensor]


def _sorted(t: Tensor) -> bool:
    return t.numel() < 2 or bool((t[1:] >= t[:-1]).all())


def group_order(keys: Tensor, n: int) -> Tensor:
    """``torch.argsort(keys, stable=True)`` for int64 ``keys`` in ``[0, n)``, faster on the CPU:
    numpy's radix sort of ``uint16`` keys for ``n <= 2^16`` (5-7x at 5e3-2e4 keys), else
    torch's sort of ``int32`` keys (about 2x at 1e6 keys; int64 beyond, and on other devices).
    The same permutation."""
    if keys.device.type != "cpu" or n > 2**31:
        return torch.argsort(keys, stable=True)
    if n <= 2**16:
        order = np.argsort(keys.numpy().astype(np.uint16), kind="stable")
        return torch.from_numpy(order.astype(np.int64, copy=False))
    return torch.argsort(keys.to(torch.int32), stable=True)


def group_rows(keys: Tensor, n: int) -> tuple[Tensor | None, Tensor, Tensor]:
    """``(perm, counts, crow)`` of int64 ``keys: (nnz,)`` in ``[0, n)``: the stable order that
    groups them (``None`` where they are grouped already), each key's count ``(n,)`` and the
    CSR row pointers ``(n + 1,)``."""
    perm = None if _sorted(keys) else group_order(keys, n)
    counts = torch.bincount(keys, minlength=n)
    crow = torch.cat([counts.new_zeros(1), torch.cumsum(counts, 0)])
    return perm, counts, crow


def _pattern(keys: Tensor, other: Tensor, n: int) -> Pattern:
    """The CSR pattern of the entries grouped by ``keys`` (``n`` rows), stably."""
    perm, _, crow = group_rows(keys, n)
    return perm, crow, other if perm is None else other.index_select(0, perm)


class CSRSum:
    """The sparse matrix ``A: (R, C)`` with entries ``(rows[e], cols[e])`` (int64 ``(nnz,)``
    each, in the entry order of the values passed to :meth:`__call__`), as ``A @ dense``.

    ``csr``, when given, is ``A``'s pattern ``(perm, crow, col)`` already built (``perm``
    ``None`` for entries grouped by row); ``rows`` may then be ``None`` if ``perm`` is
    ``None`` too (rows derived from ``crow``). Indices are trusted (the callers validate
    them). The transposed pattern is built at the first backward and kept.
    """

    def __init__(
        self,
        rows: Tensor | None,
        cols: Tensor,
        shape: tuple[int, int],
        csr: Pattern | None = None,
    ) -> None:
        if rows is None and (csr is None or csr[0] is not None):
            raise ValueError("rows may be None only with a row-grouped csr pattern (perm None)")
        self._rows, self.cols, self.shape = rows, cols, shape
        self._patterns: list[Pattern | None] = [csr, None]

    @property
    def rows(self) -> Tensor:
        """The row index of every entry, ``(nnz,)`` int64, in entry order."""
        if self._rows is None:
            _, crow, _ = self.pattern(False)
            counts = crow.diff()
            self._rows = torch.repeat_interleave(
                torch.arange(self.shape[0], device=crow.device), counts, output_size=self.nnz
            )
        return self._rows

    @property
    def nnz(self) -> int:
        """The number of entries (repeated entries counted apart)."""
        return self.cols.numel()

    @property
    def transpose_built(self) -> bool:
        """Whether the pattern of ``A^T`` has been built (for tests and diagnostics)."""
        return self._patterns[1] is not None

    def pattern(self, transposed: bool) -> Pattern:
        """The CSR pattern of ``A`` (or of ``A^T``), built at the first request and kept."""
        p = self._patterns[transposed]
        if p is None:
            if transposed:
                p = _pattern(self.cols, self.rows, self.shape[1])
            else:
                p = _pattern(self.rows, self.cols, self.shape[0])
            self._patterns[transposed] = p
        return p

    def __call__(self, dense: Tensor, vals: Tensor | None) -> Tensor:
        """``A @ dense``: ``dense (C, F)``, ``vals (nnz,)`` in entry order (``None``: all
        ones, in ``dense``'s dtype) ``-> (R, F)``; differentiable in both (twice, and
        more)."""
        return _CSRProduct.apply(dense, vals, self, False)


def _product(op: CSRSum, transposed: bool, dense: Tensor, vals: Tensor | None) -> Tensor:
    perm, crow, col = op.pattern(transposed)
    R, C = op.shape[::-1] if transposed else op.shape
    if vals is None:
        v = torch.ones(col.numel(), dtype=dense.dtype, device=dense.device)
    else:
        v = vals if perm is None else vals.index_select(0, perm)  # 2.5-3x `vals[perm]`
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*[Ss]parse CSR.*", category=UserWarning)
        A = torch.sparse_csr_tensor(crow, col, v, (R, C), check_invariants=False)
        return A @ dense


class _CSRProduct(torch.autograd.Function):
    """``A @ dense`` (``A^T @ dense`` when ``transposed``) for the values ``vals``."""

    @staticmethod
    def forward(
        ctx: Any, dense: Tensor, vals: Tensor | None, op: CSRSum, transposed: bool
    ) -> Tensor:
        ctx.op, ctx.transposed = op, transposed
        grad_vals = vals is not None and vals.requires_grad
        ctx.save_for_backward(dense if grad_vals else None, vals)
        return _product(op, transposed, dense, vals)

    @staticmethod
    def backward(ctx: Any, g: Tensor) -> tuple[Tensor | None, Tensor | None, None, None]:
        dense, vals = ctx.saved_tensors
        op, t = ctx.op, ctx.transposed
        g = g.contiguous()
        grad_dense = grad_vals = None
        if ctx.needs_input_grad[0]:
            grad_dense = _CSRProduct.apply(g, vals, op, not t)
        if ctx.needs_input_grad[1]:
            out_idx, in_idx = (op.cols, op.rows) if t else (op.rows, op.cols)
            per_entry = g.index_select(0, out_idx) * dense.index_select(0, in_idx)
            grad_vals = per_entry.sum(dim=-1)
        return grad_dense, grad_vals, None, None
