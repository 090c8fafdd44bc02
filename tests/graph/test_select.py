"""``smallest_k``: the same selection as ``torch.topk(largest=False)``, on every row shape."""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from hypergeo.graph.select import BLOCK, smallest_k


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


@pytest.mark.parametrize("shape", [(4, 778, 778), (2, 50, 4096), (3, 5, 330)])
@pytest.mark.parametrize("k", [1, 16, 20])
def test_the_kernel_sizes_of_the_search(shape: tuple[int, ...], k: int) -> None:
    scores = torch.rand(shape, generator=torch.Generator().manual_seed(0))
    assert shape[-1] // BLOCK >= 2 * k  # the blocked path, recursing for 4096
    _check(scores, k)


def test_the_smallest_are_found_wherever_they_lie() -> None:
    # all k smallest in one strided block, partly in the tail, or in the first slice only
    m, k = 8 * 125 + 3, 8
    n = m // BLOCK
    tail_and_more = torch.tensor([m - 3, m - 2, m - 1, 5, 6, 7, 8, 9])
    for cols in (3 + n * torch.arange(k), tail_and_more, torch.arange(k)):
        scores = torch.ones(2, m)
        scores[:, cols] = -torch.arange(k, dtype=torch.float32)
        _, idx = smallest_k(scores, k)
        assert set(idx[0].tolist()) == set(cols.tolist())


def test_bad_k() -> None:
    with pytest.raises(ValueError, match=r"k must be in \[1, 5\].*\(2, 5\)"):
        smallest_k(torch.zeros(2, 5), 6)
    with pytest.raises(ValueError, match="k must be"):
        smallest_k(torch.zeros(2, 5), 0)
