"""``hypergeo.knn_graph``: PyG ``edge_index`` convention against a naive per-graph loop."""

from __future__ import annotations

import graph_oracle as O
import pytest
import torch

from hypergeo import Euclidean, PoincareBall, knn_graph

CASES = {
    "ball": (PoincareBall(1.0), 1.0),
    "ball-c2": (PoincareBall(2.0), 2.0),
    "euclidean": (Euclidean(), None),
}


def naive_graph(x: torch.Tensor, k: int, batch: torch.Tensor, c: float | None, loop: bool):
    """Per target ``i``: the (up to) ``k`` nearest points of its own graph, by a full sort."""
    edges = {}
    for i in range(x.shape[0]):
        same = (batch == batch[i]).nonzero().flatten()
        if not loop:
            same = same[same != i]
        d = O.dist_matrix(x[i : i + 1], x[same], c).flatten()
        order = d.argsort()[:k]
        edges[i] = same[order].tolist()
    return edges


def check(edge_index, x, k, batch, c, loop) -> None:
    assert edge_index.dtype == torch.int64 and edge_index.shape[0] == 2
    source, target = edge_index
    assert bool((target[1:] >= target[:-1]).all()), "edges not grouped by target"
    ref = naive_graph(x, k, batch, c, loop)
    assert edge_index.shape[1] == sum(len(v) for v in ref.values())
    for i, nbrs in ref.items():
        got = source[target == i]
        assert sorted(got.tolist()) == sorted(nbrs), f"target {i}"
        assert bool((batch[got] == batch[i]).all()), "an edge crosses graphs"
        d = O.dist_matrix(x[i : i + 1], x[got], c).flatten()
        assert bool((d[1:] >= d[:-1]).all()), "a neighbourhood is not sorted by distance"
        if not loop:
            assert i not in got.tolist()


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("loop", [False, True])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_ragged_batches_match_naive_loop(name: str, loop: bool, dtype: torch.dtype) -> None:
    manifold, c = CASES[name]
    gen = torch.Generator().manual_seed(0)
    sizes = [17, 1, 40, 3, 0, 25]  # ragged, a singleton, an empty graph id, smaller than k
    batch = torch.cat([torch.full((n,), g) for g, n in enumerate(sizes)])
    x = O.in_ball(gen, (len(batch), 3), c or 1.0, 0.0, 0.99).to(dtype)
    for k in (1, 4, 6):
        check(knn_graph(x, k, batch, manifold=manifold, loop=loop), x, k, batch, c, loop)


def test_unsorted_batch_and_default_single_graph() -> None:
    gen = torch.Generator().manual_seed(1)
    x = O.in_ball(gen, (50, 4), 1.0, 0.0, 0.95)
    batch = torch.randint(0, 3, (50,), generator=gen)
    check(knn_graph(x, 5, batch, manifold=PoincareBall()), x, 5, batch, 1.0, False)
    ones = torch.zeros(50, dtype=torch.int64)
    check(knn_graph(x, 5, manifold=PoincareBall(), loop=True), x, 5, ones, 1.0, True)


def test_pyg_convention_source_is_neighbour() -> None:
    # three points on a line: 1 is nearest to 0, 2 nearest to 1 (tie broken by distance)
    x = torch.tensor([[0.0, 0.0], [0.1, 0.0], [0.35, 0.0]])
    ei = knn_graph(x, 1, manifold=PoincareBall())
    assert ei.tolist() == [[1, 0, 1], [0, 1, 2]]  # edge_index[0] = source j, [1] = target i


def test_near_duplicates_and_empty_input() -> None:
    gen = torch.Generator().manual_seed(2)
    x = O.clusters(gen, (), 4, 25, 3, 1.0, offset=1e-5).float()
    batch = torch.arange(100) % 2
    check(knn_graph(x, 8, batch, manifold=PoincareBall()), x, 8, batch, 1.0, False)
    assert knn_graph(torch.zeros(0, 3), 3, manifold=Euclidean()).shape == (2, 0)
    assert knn_graph(torch.zeros(1, 3), 3, manifold=Euclidean()).shape == (2, 0)


def test_exceptions() -> None:
    ball = PoincareBall()
    with pytest.raises(ValueError, match=r"x must have shape \(P, D\).*\(2, 4, 3\)"):
        knn_graph(torch.zeros(2, 4, 3), 2, manifold=ball)
    with pytest.raises(ValueError, match=r"batch must have shape \(P,\) = \(4,\).*\(3,\)"):
        knn_graph(torch.zeros(4, 3), 2, torch.zeros(3, dtype=torch.int64), manifold=ball)
    with pytest.raises(ValueError, match="batch must be an integer tensor"):
        knn_graph(torch.zeros(4, 3), 2, torch.zeros(4), manifold=ball)
    with pytest.raises(ValueError, match="graph ids >= 0"):
        knn_graph(torch.zeros(4, 3), 2, torch.tensor([0, -1, 0, 0]), manifold=ball)
    with pytest.raises(ValueError, match="k must be a positive integer"):
        knn_graph(torch.zeros(4, 3), 0, manifold=ball)
    with pytest.raises(ValueError, match=r"x must contain only finite.*\(4, 3\)"):
        knn_graph(torch.full((4, 3), float("nan")), 2, manifold=ball)
