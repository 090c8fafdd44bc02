"""Einstein-midpoint aggregation over neighbourhoods, masks, mesh 1-rings."""

from __future__ import annotations

import pytest
import torch
from layer_helpers import inside, random_points

import hypergeo
from hypergeo.nn import einstein_midpoint, faces_to_neighbours, neighbour_midpoint


def test_midpoint_of_identical_points_is_the_point(manifold) -> None:
    x = random_points(manifold, 4, 1, 5, scale=1.5, dtype=torch.float64).to(torch.float64)
    same = x.expand(4, 7, 5)
    w = torch.rand(4, 7, dtype=torch.float64) + 0.1
    torch.testing.assert_close(
        einstein_midpoint(same, w, manifold=manifold), x[:, 0], rtol=1e-12, atol=1e-12
    )


def test_euclidean_is_weighted_mean_and_mask_drops_points() -> None:
    x = torch.randn(3, 6, 4, dtype=torch.float64)
    w = torch.rand(3, 6, dtype=torch.float64)
    mask = torch.rand(3, 6) > 0.4
    mask[:, 0] = True
    flat = hypergeo.Euclidean()
    ww = w * mask
    ref = (ww.unsqueeze(-1) * x).sum(1) / ww.sum(1, keepdim=True)
    torch.testing.assert_close(einstein_midpoint(x, w, manifold=flat, mask=mask), ref)


def test_mask_equals_midpoint_of_the_kept_subset() -> None:
    ball = hypergeo.PoincareBall(c=0.7)
    x = random_points(ball, 8, 3, scale=1.0, dtype=torch.float64)
    mask = torch.tensor([True, False, True, True, False, True, False, True])
    got = einstein_midpoint(x, manifold=ball, mask=mask, dim=0)
    torch.testing.assert_close(got, ball.einstein_midpoint(x[mask], dim=0))


def test_neighbour_midpoint_matches_gathered_midpoint(manifold) -> None:
    x = random_points(manifold, 2, 10, 3, scale=1.0, dtype=torch.float64).to(torch.float64)
    idx = torch.randint(0, 10, (2, 10, 4))
    mask = torch.rand(2, 10, 4) > 0.3
    got = neighbour_midpoint(x, idx, manifold=manifold, mask=mask)
    for b in range(2):
        for i in range(10):
            sel = idx[b, i][mask[b, i]]
            if len(sel) == 0:
                continue
            ref = manifold.einstein_midpoint(x[b, sel], dim=0)
            torch.testing.assert_close(got[b, i], ref, rtol=1e-10, atol=1e-10)
    assert inside(manifold, got)


def test_midpoint_commutes_with_mobius_translation() -> None:
    # The gyromidpoint is equivariant under the isometries x -> a (+) x.
    ball = hypergeo.PoincareBall(c=0.7)
    x = random_points(ball, 5, 6, 3, dtype=torch.float64)
    a = random_points(ball, 3, seed=3, dtype=torch.float64)
    idx = torch.randint(0, 6, (5, 6, 3))
    moved = neighbour_midpoint(ball.mobius_add(a.expand_as(x), x), idx, manifold=ball)
    base = neighbour_midpoint(x, idx, manifold=ball)
    torch.testing.assert_close(
        moved, ball.mobius_add(a.expand_as(base), base), rtol=1e-10, atol=1e-10
    )


def test_gradcheck_neighbour_midpoint() -> None:
    ball = hypergeo.PoincareBall(c=0.7)
    x = random_points(ball, 1, 5, 3, dtype=torch.float64).requires_grad_()
    idx = torch.randint(0, 5, (1, 5, 3))
    mask = torch.tensor([[[True, True, False]] * 5])
    assert torch.autograd.gradcheck(
        lambda x: neighbour_midpoint(x, idx, manifold=ball, mask=mask), (x,)
    )


def _naive_rings(faces: torch.Tensor, n: int, include_self: bool) -> list[set[int]]:
    rings = [({i} if include_self else set()) for i in range(n)]
    for f in faces.tolist():
        for a in f:
            for b in f:
                if a != b:
                    rings[a].add(b)
    return rings


@pytest.mark.parametrize("include_self", [True, False])
def test_faces_to_neighbours_matches_naive_rings(include_self: bool) -> None:
    # an octahedron (valence 4) plus an isolated vertex 6
    faces = torch.tensor(
        [[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1], [5, 2, 1], [5, 3, 2], [5, 4, 3], [5, 1, 4]]
    )
    idx, mask = faces_to_neighbours(faces, num_vertices=7, include_self=include_self)
    rings = _naive_rings(faces, 7, include_self)
    assert idx.dtype == torch.int64 and mask.dtype == torch.bool
    assert idx.shape == (7, 5 if include_self else 4)
    for i in range(7):
        assert set(idx[i][mask[i]].tolist()) == rings[i]
        assert len(idx[i][mask[i]]) == len(rings[i])  # no duplicates
        if include_self:
            assert int(idx[i, 0]) == i
    assert (idx[~mask] == torch.arange(7).unsqueeze(1).expand_as(idx)[~mask]).all()


def test_bad_inputs() -> None:
    ball = hypergeo.PoincareBall()
    with pytest.raises(ValueError, match="faces"):
        faces_to_neighbours(torch.zeros(4, 2, dtype=torch.int64))
    with pytest.raises(ValueError, match="num_vertices"):
        faces_to_neighbours(torch.tensor([[0, 1, 5]]), num_vertices=3)
    with pytest.raises(ValueError, match="mask"):
        einstein_midpoint(torch.zeros(3, 2), manifold=ball, mask=torch.ones(3))
    with pytest.raises(ValueError, match="idx"):
        neighbour_midpoint(torch.zeros(1, 3, 2), torch.tensor([[[0, 7]]]), manifold=ball)
    with pytest.raises(ValueError, match="manifold"):
        neighbour_midpoint(torch.zeros(1, 3, 2), torch.tensor([[[0, 1]]]), manifold=None)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="dim"):
        einstein_midpoint(torch.zeros(3, 2), manifold=ball, dim=-1)
