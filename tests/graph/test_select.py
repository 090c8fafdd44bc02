"""``smallest_k`` and ``select_k``: the same selection as ``torch.topk(largest=False)``, on
every row shape, with ties, infinities and NaN."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from hypergeo.graph.select import BLOCKS, _partition_k, kth_smallest, select_k, smallest_k


def _check(scores: torch.Tensor, k: int) -> None:
    values, idx = smallest_k(scores, k)
    ref = scores.topk(k, dim=-1, largest=False).values
    assert values.shape == idx.shape == (*scores.shape[:-1], k)
    assert idx.dtype == torch.int64
    torch.testing.assert_close(values.sort(-1).values, ref, rtol=0, atol=0)
    torch.testing.assert_close(scores.gather(-1, idx), values, rtol=0, atol=0)
    # positions are distinct within a row
    s = idx.sort(-1).values
    assert bool((s[..., 1:] != s[..., :-1]).all())


@settings(max_examples=60, deadline=None)
@given(
    rows=st.integers(1, 7),
    m=st.integers(1, 700),
    k=st.integers(1, 40),
    levels=st.sampled_from([None, 3, 50]),
    seed=st.integers(0, 2**31 - 1),
)
def test_matches_topk_with_ties_and_infinities(
    rows: int, m: int, k: int, levels: int | None, seed: int
) -> None:
    k = min(k, m)
    g = torch.Generator().manual_seed(seed)
    scores = torch.rand(rows, m, generator=g, dtype=torch.float64)
    if levels is not None:  # many exact ties
        scores = (scores * levels).floor()
    scores[torch.rand(rows, m, generator=g) < 0.2] = float("inf")
    _check(scores, k)


@pytest.mark.parametrize("shape", [(4, 778, 778), (2, 50, 4096), (3, 5, 330), (16, 256, 256)])
@pytest.mark.parametrize("k", [1, 16, 20])
def test_the_kernel_sizes_of_the_search(shape: tuple[int, ...], k: int) -> None:
    scores = torch.rand(shape, generator=torch.Generator().manual_seed(0))
    # the blocked path (8 slices; 4 for the KD-tree's 256-score blocks; recursing for 4096)
    assert shape[-1] // BLOCKS[-1] >= 2 * k
    _check(scores, k)


@pytest.mark.parametrize("slices", BLOCKS)
def test_the_smallest_are_found_wherever_they_lie(slices: int) -> None:
    # all k smallest in one strided block, partly in the tail, or in the first slice only
    k = 8
    m = slices * (2 * k + 1) + 3 if slices == BLOCKS[-1] else slices * 125 + 3
    n = m // slices
    # the path under test: the first slice count with 2 k blocks is `slices`
    assert next(b for b in BLOCKS if m // b >= 2 * k) == slices
    tail = torch.tensor([m - 3, m - 2, m - 1, 5, 6, 7, 8, 9])
    for cols in (3 + n * torch.arange(min(k, slices)), tail, torch.arange(k)):
        scores = torch.ones(2, m)
        scores[:, cols] = -torch.arange(cols.numel(), dtype=torch.float32)
        _, idx = smallest_k(scores, k)
        assert set(cols.tolist()) <= set(idx[0].tolist())


def test_bad_k() -> None:
    with pytest.raises(ValueError, match=r"k must be in \[1, 5\].*\(2, 5\)"):
        smallest_k(torch.zeros(2, 5), 6)
    with pytest.raises(ValueError, match="k must be"):
        smallest_k(torch.zeros(2, 5), 0)


def _check_select(fn, scores: torch.Tensor, k: int) -> None:
    values, idx = fn(scores, k)
    ref = scores.topk(k, dim=-1, largest=False).values  # sorted, NaN last
    assert values.shape == idx.shape == (*scores.shape[:-1], k)
    assert idx.dtype == torch.int64
    torch.testing.assert_close(values.sort(-1).values, ref, rtol=0, atol=0, equal_nan=True)
    torch.testing.assert_close(scores.gather(-1, idx), values, rtol=0, atol=0, equal_nan=True)
    s = idx.sort(-1).values
    assert bool((s[..., 1:] != s[..., :-1]).all())


@settings(max_examples=80, deadline=None)
@given(
    lead=st.lists(st.integers(1, 5), min_size=1, max_size=3),
    m=st.integers(1, 300),
    k=st.integers(1, 40),
    levels=st.sampled_from([None, 2, 7, 100]),
    nan=st.sampled_from([0.0, 0.1, 0.9]),
    dtype=st.sampled_from([torch.float32, torch.float64]),
    seed=st.integers(0, 2**31 - 1),
)
def test_partition_matches_topk(
    lead: list[int], m: int, k: int, levels: int | None, nan: float, dtype, seed: int
) -> None:
    """numpy's selection: the multiset of topk's values on every row, with exact ties, +inf and
    NaN (ranked above every number, as topk does: rows with fewer than k numbers included)."""
    k = min(k, m)
    g = torch.Generator().manual_seed(seed)
    scores = torch.rand(*lead, m, generator=g, dtype=dtype)
    if levels is not None:
        scores = (scores * levels).floor()
    scores[torch.rand(scores.shape, generator=g) < 0.2] = float("inf")
    scores[torch.rand(scores.shape, generator=g) < nan] = float("nan")
    _check_select(_partition_k, scores, k)
    _check_select(select_k, scores, k)


def test_select_k_takes_topk_where_numpy_cannot() -> None:
    """half precision and non-contiguous rows: the same selection."""
    g = torch.Generator().manual_seed(3)
    half = torch.rand(6, 50, generator=g).half()
    _check_select(select_k, half, 7)
    wide = torch.rand(40, 6, generator=g, dtype=torch.float64).t()  # rows not contiguous
    _check_select(select_k, wide, 5)
    _check_select(select_k, torch.empty(0, 9), 3)


def test_the_search_kernel_widths_with_partition() -> None:
    """the block stage's rows (64 block minima, 80 candidates, k + SPARE exact scores)."""
    g = torch.Generator().manual_seed(4)
    for m, k in ((64, 20), (80, 20), (20, 16), (256, 20), (778, 20)):  # 1-4 chunks of rows
        _check_select(_partition_k, torch.rand(16, 256, m, generator=g), k)


def test_a_nan_row_beside_a_tied_row() -> None:
    """a row short of k numbers (NaN) and a tied row whose surplus makes up the count."""
    nan = float("nan")
    scores = torch.tensor([[nan, nan, nan, 1.0, nan, nan], [0.0] * 6])
    _check_select(_partition_k, scores, 3)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64, torch.float16])
def test_kth_smallest_is_kthvalue(dtype) -> None:
    """the same value as torch.kthvalue (numpy's on CPU float32 / float64), ties and inf."""
    g = torch.Generator().manual_seed(5)
    # one numpy call, and rows in chunks of CHUNK_ELEMS with a shorter last chunk
    for shape in ((3, 7, 41), (2, 7001, 41)):
        scores = (torch.rand(shape, generator=g) * 5).floor().to(dtype)
        scores[torch.rand(scores.shape, generator=g) < 0.3] = float("inf")
        for k in (1, 2, 20, 41):
            ref = scores.kthvalue(k, dim=-1, keepdim=True).values
            torch.testing.assert_close(kth_smallest(scores, k), ref, rtol=0, atol=0)
