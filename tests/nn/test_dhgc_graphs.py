"""``DHGC`` in PyG's layouts: ragged ``batch``, dense ``point_mask``, given ``edge_index``.

Each layout is compared with the loop a user would write (one cloud at a time through the
dense layer, float32 to 1e-6), and the edge-list path with the neighbour-list path it must
equal; graphs smaller than ``k`` get all their points (PyG's ``knn_graph`` convention).
"""

from __future__ import annotations

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from layer_helpers import random_points, randomise_biases

import hypergeo
from hypergeo.graph import (
    add_remaining_self_loops,
    edge_index_to_neighbours,
    from_dense_batch,
    to_dense_batch,
)
from hypergeo.nn import DHGC, edge_midpoint, neighbour_midpoint


def _clouds(manifold, sizes, d=3, seed=0, shuffle=True):
    g = torch.Generator().manual_seed(seed)
    batch = torch.cat([torch.full((n,), i, dtype=torch.int64) for i, n in enumerate(sizes)])
    if shuffle:
        batch = batch[torch.randperm(batch.numel(), generator=g)]
    x = random_points(manifold, batch.numel(), d, scale=0.6, seed=seed)
    return x, batch


def _loop(layer: DHGC, x: torch.Tensor, batch: torch.Tensor) -> torch.Tensor:
    """One cloud at a time through the dense dynamic layer (k capped at the cloud size)."""
    out = x.new_empty(x.shape[0], layer.out_dim)
    k = layer.k
    try:
        for g in torch.unique(batch).tolist():
            sel = (batch == g).nonzero().flatten()
            layer.k = min(k, sel.numel())
            out[sel] = layer(x[sel].unsqueeze(0)).squeeze(0)
    finally:
        layer.k = k
    return out


def _layer(manifold, k=5, d_in=3, d_out=6) -> DHGC:
    layer = DHGC(d_in, d_out, k, manifold)
    randomise_biases(layer)
    return layer


def test_ragged_batch_equals_per_cloud_loop(manifold) -> None:
    x, batch = _clouds(manifold, [20, 3, 40, 1, 9])
    layer = _layer(manifold)
    got = layer(x, batch=batch)
    assert got.shape == (x.shape[0], 6)
    torch.testing.assert_close(got, _loop(layer, x, batch), rtol=1e-6, atol=1e-6)


@settings(max_examples=20, deadline=None)
@given(sizes=st.lists(st.integers(1, 15), min_size=1, max_size=4), k=st.integers(1, 8))
def test_fuzz_ragged_sizes_including_smaller_than_k(sizes: list[int], k: int) -> None:
    """In float64 (the layouts' equality is structural: float32 outputs near the boundary
    differ by rounding amplified beyond a fixed 1e-6), the layer seeded per example (the
    same example, the same weights)."""
    ball = hypergeo.PoincareBall(c=0.7)
    x, batch = _clouds(ball, sizes, seed=sum(sizes) + k)
    torch.manual_seed(sum(sizes) + k)
    layer = _layer(ball, k=k).double()
    x = x.double()
    torch.testing.assert_close(
        layer(x, batch=batch), _loop(layer, x, batch), rtol=1e-10, atol=1e-10
    )


@pytest.mark.parametrize("n", [1, 3, 4])
def test_a_dense_cloud_smaller_than_k_gets_all_its_points(manifold, n: int) -> None:
    """The dense dynamic path follows the documented convention of the ragged one (issue 25,
    item 7): a cloud of ``n < k`` points is the graph of all ``n``, with or without ``batch``,
    with or without a batch axis; ``knn`` / ``knn_indices`` (dense ``(..., N, k)`` outputs)
    keep refusing such a ``k``."""
    x = random_points(manifold, 2, n, 3)
    layer = _layer(manifold, k=6)
    full = DHGC(3, 6, n, manifold)
    full.load_state_dict(layer.state_dict())
    got = layer(x)
    torch.testing.assert_close(got, full(x), rtol=1e-6, atol=1e-6)
    assert layer.neighbours(x).shape == (2, n, n)
    flat = layer(x.reshape(2 * n, -1), batch=torch.arange(2).repeat_interleave(n))
    torch.testing.assert_close(got.reshape(2 * n, -1), flat, rtol=1e-6, atol=1e-6)
    torch.testing.assert_close(layer(x[0]), got[0], rtol=1e-6, atol=1e-6)  # one cloud, no batch
    with pytest.raises(ValueError, match="k must be at most the number of candidates"):
        hypergeo.knn_indices(x, 6, manifold=manifold)
    with pytest.raises(ValueError, match="k must be at most the number of candidates"):
        hypergeo.knn(x, 6, manifold=manifold)


def test_point_mask_equals_loop_and_padding_is_origin(manifold) -> None:
    x, batch = _clouds(manifold, [12, 4, 30], shuffle=False)
    dense, mask = to_dense_batch(x, batch)
    dense = dense.masked_fill(~mask.unsqueeze(-1), 5.0)  # off the ball: padding is ignored
    layer = _layer(manifold)
    got = layer(dense, point_mask=mask)
    assert torch.equal(got[~mask], torch.zeros_like(got[~mask]))
    torch.testing.assert_close(from_dense_batch(got, batch), _loop(layer, x, batch))
    # gradients reach the real points only
    dense = dense.detach().requires_grad_()
    layer(dense, point_mask=mask).sum().backward()
    assert torch.equal(dense.grad[~mask], torch.zeros_like(dense.grad[~mask]))
    assert torch.isfinite(dense.grad).all()


def test_edge_index_equals_neighbour_lists_with_self_loops(manifold) -> None:
    x = random_points(manifold, 30, 4, dtype=torch.float64)
    g = torch.Generator().manual_seed(3)
    ei = torch.randint(0, 30, (2, 90), generator=g)
    ei = ei[:, ei[0] != ei[1]]
    layer = _layer(manifold, k=None, d_in=4).double()
    got = layer(x, ei)
    idx, mask = edge_index_to_neighbours(add_remaining_self_loops(ei, 30), 30)
    ref = layer(x, idx=idx.unsqueeze(0), mask=mask.unsqueeze(0))
    torch.testing.assert_close(got, ref.squeeze(0), rtol=1e-10, atol=1e-10)
    # leading axes share the graph
    xb = torch.stack([x, x.flip(0)])
    torch.testing.assert_close(layer(xb, ei)[0], got, rtol=1e-12, atol=1e-12)
    # without self loops: an isolated node maps to act(origin) = origin
    bare = DHGC(4, 6, None, manifold, add_self_loops=False).double()
    out = bare(x, torch.tensor([[0], [1]]))
    assert torch.equal(out[2:], torch.zeros_like(out[2:]))


def test_dynamic_graph_as_edge_index_equals_batch_path() -> None:
    ball = hypergeo.PoincareBall(c=1.3)
    x, batch = _clouds(ball, [15, 8, 25], seed=4)
    layer = _layer(ball, k=6)
    ei = hypergeo.knn_graph(x, 6, batch, loop=True, manifold=ball)
    fixed = DHGC(3, 6, None, ball)
    fixed.load_state_dict(layer.state_dict())
    torch.testing.assert_close(fixed(x, ei), layer(x, batch=batch), rtol=0, atol=0)


@pytest.mark.parametrize("scale", [0.3, 20.0])
def test_edge_midpoint_equals_gathered_einstein_midpoint(scale: float) -> None:
    """Both kernel paths (fast sums, exact edge-by-edge spread near the boundary)."""
    ball = hypergeo.PoincareBall(c=0.7)
    x = random_points(ball, 12, 5, scale=scale, dtype=torch.float64)
    ei = torch.tensor([[0, 1, 2, 3, 4, 5, 6, 0], [1, 1, 1, 2, 2, 0, 0, 3]])
    w = torch.rand(8, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    for weights in (None, w):
        got = edge_midpoint(x, ei, manifold=ball, weights=weights)
        for t in range(12):
            e = (ei[1] == t).nonzero().flatten()
            if e.numel() == 0:
                assert torch.equal(got[t], torch.zeros(5, dtype=torch.float64))
                continue
            wt = None if weights is None else weights[e]
            ref = ball.einstein_midpoint(x[ei[0, e]], wt)
            torch.testing.assert_close(got[t], ref, rtol=1e-9, atol=1e-12)
    # equal to the neighbour-list midpoint of the converted graph
    idx, mask = edge_index_to_neighbours(ei, 12)
    torch.testing.assert_close(
        edge_midpoint(x, ei, manifold=ball), neighbour_midpoint(x, idx, manifold=ball, mask=mask)
    )


def test_edge_path_gradcheck_float64() -> None:
    ball = hypergeo.PoincareBall(c=0.7, learnable=True)
    layer = DHGC(3, 2, None, ball).double()
    randomise_biases(layer)
    x = random_points(ball, 6, 3, dtype=torch.float64).requires_grad_()
    ei = torch.tensor([[1, 2, 3, 4, 5, 0, 2], [0, 0, 1, 2, 3, 4, 5]])
    names = [n for n, _ in layer.named_parameters()]

    def f(x, *params):
        return torch.func.functional_call(layer, dict(zip(names, params, strict=True)), (x, ei))

    assert torch.autograd.gradcheck(
        f, (x, *(p.detach().clone().requires_grad_() for p in layer.parameters()))
    )


def test_layout_errors_name_the_argument() -> None:
    ball = hypergeo.PoincareBall()
    layer = DHGC(3, 4, 4, ball)
    x = random_points(ball, 10, 3)
    batch = torch.zeros(10, dtype=torch.int64)
    with pytest.raises(ValueError, match=r"edge_index must have shape \(2, E\).*batch="):
        layer(x, batch)  # DynamicEdgeConv's positional batch: pointed to batch=
    with pytest.raises(ValueError, match=r"edge_index must have shape .*idx="):
        layer(x.unsqueeze(0), torch.zeros(1, 10, 4, dtype=torch.int64))  # old positional idx
    with pytest.raises(ValueError, match=r"edge_index must hold node indices in \[0, 10\)"):
        layer(x, torch.tensor([[0, 10], [1, 2]]))
    with pytest.raises(ValueError, match="at most one of edge_index, batch"):
        layer(x, torch.tensor([[0], [1]]), batch)
    with pytest.raises(ValueError, match=r"x must have shape \(P, 3\).*point_mask"):
        layer(x.unsqueeze(0), batch=batch)
    with pytest.raises(ValueError, match=r"batch must have shape \(P,\) = \(10,\)"):
        layer(x, batch=batch[:4])
    with pytest.raises(ValueError, match=r"point_mask must be a bool tensor of shape .*\(1, 10\)"):
        layer(x.unsqueeze(0), point_mask=torch.ones(1, 10))
    with pytest.raises(ValueError, match=r"idx must hold point indices in \[0, 10\).*\(1, 10, 3\)"):
        layer(x.unsqueeze(0), idx=torch.full((1, 10, 2), 12))
    with pytest.raises(ValueError, match="built with k=None"):
        DHGC(3, 4, None, ball)(x)
    with pytest.raises(ValueError, match=r"^x must contain only finite"):
        layer(x.masked_fill(x > 0.1, float("nan")), torch.tensor([[0], [1]]))
