"""The KD-tree search (``algorithm="kd_tree"``): exact against a float64 brute force, the same
neighbour sets as ``algorithm="brute"`` (ties handled explicitly), on random and adversarial
clouds of the ball, the hyperboloid and flat space; the tree and its bounds; the choice of
``algorithm="auto"``; memory.

Small clouds exercise every stage with the default constants (blocks of 128 slots, leaves of
16) and with tiny ones (the ``tiny`` fixture: leaves of 4, blocks of 16, chunks of a few
dozen), which split the same searches into many chunks, blocks and traversal levels.
"""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap
from fractions import Fraction

import graph_oracle as O
import mpmath
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import hypergeo
from hypergeo import Euclidean, Lorentz, PoincareBall, knn, knn_graph, knn_indices
from hypergeo import lorentz as L
from hypergeo.graph import index as I
from hypergeo.graph import index_search as S
from hypergeo.manifolds.ranking import NeighbourRanking

SETTINGS = settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])

MODELS = {
    "ball": (lambda: PoincareBall(1.0), 1.0),
    "ball-c0.3": (lambda: PoincareBall(0.3), 0.3),
    "flat": (lambda: Euclidean(), None),
    "lorentz": (lambda: Lorentz(1.0), 1.0),
}


@pytest.fixture
def tiny(monkeypatch):
    """Leaves of 4, query blocks of 16 searched against reference blocks of 64 and chunks of
    a few dozen: many of each on small clouds."""
    monkeypatch.setattr(I, "LEAF_SIZE", 4)
    monkeypatch.setattr(S, "BLOCK", 16)
    monkeypatch.setattr(S, "REF_BLOCK", 64)
    monkeypatch.setattr(S, "QUERY_CHUNK", 128)
    monkeypatch.setattr(S, "COLLECT_PAIRS", 256)
    monkeypatch.setattr(S, "RERANK_PAIRS", 256)


@pytest.fixture(params=["default", "tiny", "tiny-equal-blocks"])
def config(request, monkeypatch):
    if request.param.startswith("tiny"):
        request.getfixturevalue("tiny")
    if request.param == "tiny-equal-blocks":  # each query block against itself
        monkeypatch.setattr(S, "REF_BLOCK", 16)
    return request.param


def cloud(name: str, regime: str, gen: torch.Generator, shape: tuple[int, ...], dtype):
    """Points of model ``name`` (``shape = (..., N, D)`` in ball/flat coordinates; the
    hyperboloid gets ``D + 1``) in one regime."""
    _, c = MODELS[name]
    cc = 1.0 if c is None else c
    *batch, n, d = shape
    if name == "lorentz":
        if regime == "boundary":  # far out: s r up to 6 (float32) or 9 (float64; the
            # oracle's accuracy, 1e-16 cosh(s r)^2, ends there; the bounds test goes to 20)
            hi = 6.0 if dtype == torch.float32 else 9.0
            x = O.hyperboloid_points(gen, (*batch, n, d + 1), cc, 3.0, hi)
        elif regime == "clusters":  # n // 10 clusters of 10, the rest scattered
            parts = []
            for _ in range(math.prod(batch)):
                c10 = O.hyperboloid_clusters(gen, n // 10, 10, d, cc, 3.0, 1e-4)
                rest = O.hyperboloid_points(gen, (n - c10.shape[0], d + 1), cc, 0.0, 3.0)
                parts.append(torch.cat([c10, rest]))
            x = torch.stack(parts).view(*batch, n, d + 1)
        else:
            x = O.hyperboloid_points(gen, (*batch, n, d + 1), cc, 0.0, 3.0)
        return L.project(x.to(dtype), c=cc)
    if regime == "boundary":
        x = O.in_ball(gen, (*batch, n, d), cc, 0.99, 0.9999)
    elif regime == "clusters":  # n // 10 clusters of 10 near-duplicates, the rest scattered
        c10 = O.clusters(gen, tuple(batch), n // 10, 10, d, cc, offset=1e-5)
        rest = O.in_ball(gen, (*batch, n - c10.shape[-2], d), cc, 0.0, 0.95)
        x = torch.cat([c10, rest], dim=-2)
    else:
        x = O.in_ball(gen, (*batch, n, d), cc, 0.0, 0.95)
    if name == "flat":
        x = 3.0 * x
    return x.to(dtype)


def full_distances(name: str, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    _, c = MODELS[name]
    if name == "lorentz":
        return O.lorentz_dist_matrix(x, y, c)
    return O.dist_matrix(x, y, c)


def tolerance(name: str, x: torch.Tensor) -> tuple[float, float]:
    """``(rtol, atol)`` of a distance in ``x``'s dtype (the hyperboloid: its resolution)."""
    rtol = 1e-5 if x.dtype == torch.float32 else 1e-10
    atol = 1e-9 if x.dtype == torch.float32 else 1e-14
    if name == "lorentz":  # the resolution far out, and the oracle's accuracy 1e-16 cosh^2
        rho = float(torch.asinh(x[..., 1:].double().norm(dim=-1)).max())
        atol = 8 * torch.finfo(x.dtype).eps * math.cosh(rho)
        rtol = max(rtol, 4e-16 * math.cosh(rho) ** 2)
    return rtol, atol


def reference(name, x, y, exclude_self):
    full = full_distances(name, x, x if y is None else y)
    if exclude_self:
        n = min(full.shape[-2:])
        full[..., torch.arange(n), torch.arange(n)] = math.inf
    return full


def assert_exact(name, res, x, y, k, exclude_self=False) -> None:
    """Every neighbour within the true k-th distance (to rounding), exact distances, sorted,
    unique, self excluded when asked."""
    full = reference(name, x, y, exclude_self)
    idx, dist = res
    assert idx.dtype == torch.int64 and idx.shape == dist.shape == (*full.shape[:-1], k)
    true = full.gather(-1, idx)
    assert bool(torch.isfinite(true).all()), "a masked (self) index was returned"
    rtol, atol = tolerance(name, torch.cat([x, x if y is None else y], dim=-2))
    kth = full.sort(dim=-1).values[..., k - 1 : k]
    assert bool((true <= kth * (1 + rtol) + atol).all()), "a neighbour beyond the true k-th"
    torch.testing.assert_close(dist.double(), true, rtol=rtol, atol=atol)
    assert bool((dist[..., 1:] >= dist[..., :-1]).all()), "not sorted"
    srt = idx.sort(dim=-1).values
    assert bool((srt[..., 1:] != srt[..., :-1]).all()), "a neighbour returned twice"


def assert_same_sets(name, a, b, x, y, k, exclude_self=False) -> None:
    """``a`` and ``b`` (index tensors ``(..., N, k)``) hold the same neighbours, except in rows
    where the k-th and the (k+1)-th true distances tie (to rounding): there, the same
    distances."""
    full = reference(name, x, y, exclude_self)
    srt = full.sort(dim=-1).values
    rtol, atol = tolerance(name, torch.cat([x, x if y is None else y], dim=-2))
    kth = srt[..., k - 1]
    nxt = srt[..., k] if srt.shape[-1] > k else torch.full_like(kth, math.inf)
    tie = nxt <= kth * (1 + 2 * rtol) + 2 * atol
    same = (a.sort(dim=-1).values == b.sort(dim=-1).values).all(dim=-1)
    assert bool((same | tie).all()), f"{int((~same & ~tie).sum())} rows differ without a tie"
    da, db = full.gather(-1, a).sort(dim=-1).values, full.gather(-1, b).sort(dim=-1).values
    torch.testing.assert_close(da, db, rtol=2 * rtol, atol=2 * atol)


# ----------------------------------------------------------------------------- exactness


@pytest.mark.parametrize("name", list(MODELS))
@pytest.mark.parametrize("regime", ["random", "boundary", "clusters"])
def test_against_brute_force(config, name, regime) -> None:
    make, _ = MODELS[name]
    gen = torch.Generator().manual_seed(len(name) * 7 + len(regime))
    dtype = torch.float32 if config == "default" else torch.float64
    for dim, n, k, ex in ((2, 300, 8, True), (3, 260, 16, False), (5, 160, 6, True)):
        x = cloud(name, regime, gen, (n, dim), dtype)
        res = knn(x, k, manifold=make(), loop=not ex, algorithm="kd_tree")
        assert_exact(name, res, x, None, k, ex)
        ref = knn_indices(x, k, manifold=make(), loop=not ex, algorithm="brute")
        assert_same_sets(name, res.idx, ref, x, None, k, ex)


def test_projected_sphere_through_the_same_hook(tiny) -> None:
    """The projected sphere (positive curvature) is a conformal model: the same chart hook,
    exact against a float64 ``2/s arcsin(s sqrt(delta))`` and the brute force's sets."""
    gen = torch.Generator().manual_seed(11)
    sphere = hypergeo.SphereProjection(0.5)
    x = 1.5 * torch.randn(2, 240, 3, generator=gen, dtype=torch.float64)
    res = knn(x, 9, manifold=sphere, loop=False, algorithm="kd_tree")
    ref = knn(x, 9, manifold=sphere, loop=False, algorithm="brute")
    sq = (x.unsqueeze(-2) - x.unsqueeze(-3)).square().sum(-1)
    L_ = 1 + 0.5 * x.square().sum(-1)
    full = (
        2 / math.sqrt(0.5) * torch.asin((0.5 * sq / (L_.unsqueeze(-1) * L_.unsqueeze(-2))).sqrt())
    )
    full.diagonal(dim1=-2, dim2=-1).fill_(math.inf)
    kth = full.sort(dim=-1).values[..., 8:9]
    assert bool((full.gather(-1, res.idx) <= kth * (1 + 1e-12)).all())
    torch.testing.assert_close(res.dist, full.gather(-1, res.idx), rtol=1e-10, atol=1e-13)
    same = (res.idx.sort(-1).values == ref.idx.sort(-1).values).all(-1)
    nxt = full.sort(dim=-1).values[..., 9]
    assert bool((same | (nxt <= kth[..., 0] * (1 + 1e-12))).all())


@pytest.mark.parametrize("name", list(MODELS))
def test_queries_against_other_points(tiny, name) -> None:
    make, _ = MODELS[name]
    gen = torch.Generator().manual_seed(3)
    x = cloud(name, "random", gen, (2, 80, 3), torch.float32)
    y = cloud(name, "clusters", gen, (2, 200, 3), torch.float32)
    for ex in (False, True):  # exclude_self with another y: y's point of the query's index
        res = knn(x, 7, y, manifold=make(), loop=not ex, algorithm="kd_tree")
        assert_exact(name, res, x, y, 7, ex)
        ref = knn_indices(x, 7, y, manifold=make(), loop=not ex, algorithm="brute")
        assert_same_sets(name, res.idx, ref, x, y, 7, ex)


def test_batch_broadcasts_and_more_queries_than_points(tiny) -> None:
    gen = torch.Generator().manual_seed(4)
    ball = PoincareBall()
    x = cloud("ball", "random", gen, (3, 200, 2), torch.float64)
    y = cloud("ball", "random", gen, (1, 120, 2), torch.float64)  # broadcast over the batch
    res = knn(x, 5, y, manifold=ball, loop=False, algorithm="kd_tree")
    assert_exact("ball", res, x, y.expand(3, -1, -1), 5, True)


@pytest.mark.parametrize("name", ["ball", "lorentz"])
def test_adversarial_clouds(tiny, name) -> None:
    """Coincident points (more than a leaf, than k, than a block), an exact grid (ties), a
    tight cluster in one leaf with far outliers, each point duplicated."""
    make, c = MODELS[name]
    manifold = make()
    gen = torch.Generator().manual_seed(5)

    def lift(p: torch.Tensor) -> torch.Tensor:
        return O.on_hyperboloid(p.double(), c).to(p.dtype) if name == "lorentz" else p

    same = lift(torch.full((150, 3), 0.2, dtype=torch.float64))
    res = knn(same, 9, manifold=manifold, loop=False, algorithm="kd_tree")
    assert float(res.dist.abs().max()) == 0.0
    assert bool((res.idx != torch.arange(150).view(-1, 1)).all())
    grid = lift(torch.cartesian_prod(*[torch.arange(6.0)] * 3).div(20).double())
    res = knn(grid, 7, manifold=manifold, loop=False, algorithm="kd_tree")
    assert_exact(name, res, grid, None, 7, True)
    cell = torch.cat(
        [
            0.3 + 1e-9 * torch.randn(100, 3, generator=gen, dtype=torch.float64),
            O.in_ball(gen, (30, 3), 1.0, 0.5, 0.9),
        ]
    )
    cell = lift(cell)
    res = knn(cell, 12, manifold=manifold, loop=False, algorithm="kd_tree")
    assert_exact(name, res, cell, None, 12, True)
    p = cloud("ball", "random", gen, (80, 3), torch.float32)
    twins = lift(torch.cat([p, p]))
    res = knn(twins, 1, manifold=manifold, loop=False, algorithm="kd_tree")
    assert torch.equal(res.idx[:, 0], (torch.arange(160) + 80) % 160)


@pytest.mark.parametrize("name", ["ball", "flat"])
def test_k_beyond_leaves_and_blocks(config, name) -> None:
    """k larger than a leaf and than a block, up to every candidate (k = N, k = N - 1
    without self)."""
    make, _ = MODELS[name]
    gen = torch.Generator().manual_seed(6)
    x = cloud(name, "random", gen, (140, 3), torch.float32)
    for k, ex in ((40, False), (139, True), (140, False)):
        res = knn(x, k, manifold=make(), loop=not ex, algorithm="kd_tree")
        assert_exact(name, res, x, None, k, ex)


def test_ragged_batches_and_masks(tiny) -> None:
    """knn_graph over graphs of sizes 0, 1, fewer than k and many; knn with batch_x and with
    masks: the same graphs and neighbour sets as the brute force."""
    gen = torch.Generator().manual_seed(7)
    for name in ("ball", "lorentz"):
        make, _ = MODELS[name]
        sizes = [60, 1, 0, 3, 100, 7]
        batch = torch.cat([torch.full((n,), g) for g, n in enumerate(sizes)])
        x = cloud(name, "random", gen, (len(batch), 3), torch.float32)
        for loop in (False, True):
            a = knn_graph(x, 5, batch, loop, manifold=make(), algorithm="kd_tree")
            b = knn_graph(x, 5, batch, loop, manifold=make(), algorithm="brute")
            assert a.shape == b.shape
            for i in range(len(batch)):  # the same sources per target (ties aside)
                sa = sorted(a[0][a[1] == i].tolist())
                sb = sorted(b[0][b[1] == i].tolist())
                if sa != sb:
                    d = full_distances(name, x[i : i + 1], x).flatten()
                    assert sorted(d[sa].tolist()) == pytest.approx(sorted(d[sb].tolist()), rel=1e-5)
        big = torch.cat([torch.full((n,), g) for g, n in enumerate([60, 100, 30])])
        xb = cloud(name, "random", gen, (len(big), 3), torch.float32)
        ia = knn_indices(xb, 6, manifold=make(), batch_x=big, loop=False, algorithm="kd_tree")
        ib = knn_indices(xb, 6, manifold=make(), batch_x=big, loop=False, algorithm="brute")
        assert bool((big[ia] == big.view(-1, 1)).all()), "a neighbour crosses graphs"
        dense, mask = hypergeo.graph.to_dense_batch(xb, big)
        if name == "lorentz":  # the padding must be a point of the hyperboloid
            dense = torch.where(mask.unsqueeze(-1), dense, Lorentz().origin(4))
        ra = knn(dense, 6, manifold=make(), mask_x=mask, loop=False, algorithm="kd_tree")
        rb = knn(dense, 6, manifold=make(), mask_x=mask, loop=False, algorithm="brute")
        real = mask.unsqueeze(-1).expand_as(ra.idx)
        assert bool(mask.gather(1, ra.idx.flatten(1)).view_as(ra.idx)[real].all())
        torch.testing.assert_close(ra.dist[real], rb.dist[real], rtol=1e-5, atol=1e-6)
        assert ia.shape == ib.shape


@SETTINGS
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(2, 200),
    dim=st.integers(1, 5),
    k=st.integers(1, 20),
    name=st.sampled_from(list(MODELS)),
    regime=st.sampled_from(["random", "boundary", "clusters"]),
    exclude_self=st.booleans(),
)
def test_property_exact(seed, n, dim, k, name, regime, exclude_self) -> None:
    make, _ = MODELS[name]
    k = min(k, n - int(exclude_self))
    if k < 1:
        return
    gen = torch.Generator().manual_seed(seed)
    x = cloud(name, regime, gen, (n, dim), torch.float64)
    res = knn(x, k, manifold=make(), loop=not exclude_self, algorithm="kd_tree")
    assert_exact(name, res, x, None, k, exclude_self)


def test_degenerate_cloud_falls_back_to_brute_force(tiny, monkeypatch) -> None:
    """Beyond the pair budget (coincident points the hyperboloid's bounds cannot separate),
    the search is the brute force: still exact."""
    monkeypatch.setattr(S, "PAIR_BUDGET", 16)
    calls = []
    original = S.search
    monkeypatch.setattr(
        S, "search", lambda *a, **kw: calls.append(a[1].shape) or original(*a, **kw)
    )
    x = O.on_hyperboloid(torch.full((200, 2), 0.5, dtype=torch.float64), 1.0)
    res = knn(x, 4, manifold=Lorentz(), loop=False, algorithm="kd_tree")
    assert float(res.dist.max()) == 0.0
    assert any(s[1] == 200 for s in calls), "no brute-force search of all 200 points"


def test_gradients_equal_the_brute_force_path() -> None:
    gen = torch.Generator().manual_seed(8)
    for name in ("ball", "lorentz"):
        make, _ = MODELS[name]
        x0 = cloud(name, "random", gen, (300, 3), torch.float64)
        grads = []
        for algorithm in ("kd_tree", "brute"):
            x = x0.clone().requires_grad_(True)
            res = knn(x, 6, manifold=make(), loop=False, algorithm=algorithm)
            res.dist.pow(2).sum().backward()
            grads.append((res.idx, x.grad))
        assert torch.equal(grads[0][0].sort(-1).values, grads[1][0].sort(-1).values)
        torch.testing.assert_close(grads[0][1], grads[1][1], rtol=1e-12, atol=1e-12)
    c = torch.tensor(0.7, dtype=torch.float64)
    ball = PoincareBall(0.7, learnable=True)
    x = cloud("ball", "random", gen, (300, 2), torch.float64) * math.sqrt(1 / 0.7)
    res = knn(x, 4, manifold=ball, algorithm="kd_tree")
    res.dist.sum().backward()
    assert ball.raw_c.grad is not None and bool(torch.isfinite(ball.raw_c.grad))
    del c


# --------------------------------------------------------------------- tree and bounds


def test_tree_partitions_the_points() -> None:
    """Every slot holds one point or padding, leaves hold equal slot counts, each node's box is
    the tight box of its valid points, ties of the median are split exactly."""
    gen = torch.Generator().manual_seed(9)
    z = torch.randn(2, 333, 3, generator=gen, dtype=torch.float64)
    z[0, :100] = 0.25  # a third of one set on a single point: ties at every split
    valid = torch.rand(2, 333, generator=gen) > 0.1
    t = I.build(z, None, valid, 8)
    for b in range(2):
        o = t.order[b]
        real = o[o < 333]
        assert torch.equal(real.sort().values, torch.arange(333))
        assert torch.equal(t.valid[b], (o < 333) & valid[b].gather(0, o.clamp_max(332)))
    nl, L = t.num_leaves, t.leaf
    zs = z.gather(1, t.order.clamp_max(332).unsqueeze(-1).expand(-1, -1, 3))
    for node in range(1, 2 * nl):
        level = node.bit_length() - 1
        size = t.slots >> level
        a = (node - (1 << level)) * size
        pts = zs[:, a : a + size]
        ok = t.valid[:, a : a + size]
        for b in range(2):
            inside = pts[b][ok[b]]
            assert int(t.count[b, node]) == inside.shape[0]
            if inside.shape[0]:
                assert torch.equal(t.lo[b, node], inside.amin(0))
                assert torch.equal(t.hi[b, node], inside.amax(0))
    assert t.slots == nl * L and nl * L >= 333 > nl * L // 2


def _exact_ball_score(x, y, w) -> Fraction:
    """``w |x - y|^2`` in exact rational arithmetic from the float values."""
    return Fraction(w) * sum((Fraction(a) - Fraction(b)) ** 2 for a, b in zip(x, y, strict=True))


def test_bounds_are_rigorous_for_the_ball() -> None:
    """Box and pair bounds against exact rational arithmetic, near-coincident to far pairs."""
    gen = torch.Generator().manual_seed(10)
    ball = PoincareBall()
    rk = ball.neighbour_ranking(torch.zeros(1))
    for scale in (1e-7, 1e-3, 1.0):
        x = cloud("ball", "boundary", gen, (1, 60, 3), torch.float32)
        y = (x + scale * torch.randn(x.shape, generator=gen)).clamp(-0.57, 0.57)
        ch = rk.index_chart(x, y)
        lb = I.box_lower_bound(ch.zx[0], ch.zx[0], None, ch.zy[0], ch.zy[0], ch.wy[0], ch)
        ub = I.pair_upper_bound(ch.zx[0], None, ch.zy[0], ch.wy[0], ch)
        for i in range(60):
            exact = _exact_ball_score(
                ch.zx[0, i].tolist(), ch.zy[0, i].tolist(), float(ch.wy[0, i])
            )
            assert Fraction(float(lb[i])) <= exact <= Fraction(float(ub[i]))
        # a box around several points: below every score of its points
        lo, hi = ch.zy[0].amin(0), ch.zy[0].amax(0)
        w = ch.wy[0].min()
        blb = I.box_lower_bound(
            ch.zx[0], ch.zx[0], None, lo.expand(60, 3), hi.expand(60, 3), w.expand(60), ch
        )
        for i in range(60):
            exact = min(
                _exact_ball_score(ch.zx[0, i].tolist(), ch.zy[0, j].tolist(), float(ch.wy[0, j]))
                for j in range(60)
            )
            assert Fraction(float(blb[i])) <= exact


def test_bounds_are_rigorous_for_the_hyperboloid() -> None:
    """The chart of the hyperboloid (its image on the ball, rounded) bounds ``m^2 =
    sinh^2(d / 2)``, computed in 50 digits, out to ``s r = 20``."""
    gen = torch.Generator().manual_seed(11)
    rk = Lorentz().neighbour_ranking(torch.zeros(1))
    mpmath.mp.dps = 50
    for lo_r, hi_r, spread in ((0.0, 1.0, 1e-6), (5.0, 10.0, 1e-3), (15.0, 20.0, 1e-7)):
        x = O.hyperboloid_points(gen, (1, 40, 4), 1.0, lo_r, hi_r)
        y = L.project(
            x + spread * x[..., :1] * torch.randn(x.shape, generator=gen, dtype=torch.float64),
            c=1.0,
        )
        ch = rk.index_chart(x, y)
        lb = I.box_lower_bound(ch.zx[0], ch.zx[0], ch.wx[0], ch.zy[0], ch.zy[0], ch.wy[0], ch)
        ub = I.pair_upper_bound(ch.zx[0], ch.wx[0], ch.zy[0], ch.wy[0], ch)
        for i in range(40):
            a = [mpmath.mpf(v) for v in x[0, i, 1:].tolist()]
            b = [mpmath.mpf(v) for v in y[0, i, 1:].tolist()]
            a0 = mpmath.sqrt(1 + sum(v * v for v in a))
            b0 = mpmath.sqrt(1 + sum(v * v for v in b))
            m2 = (sum((p - q) ** 2 for p, q in zip(a, b, strict=True)) - (a0 - b0) ** 2) / 4
            assert mpmath.mpf(float(lb[i])) <= m2 <= mpmath.mpf(float(ub[i])), (lo_r, i)


# ------------------------------------------------------------------ choice and errors


def test_auto_takes_the_tree_for_large_low_dimensional_clouds() -> None:
    rk = PoincareBall().neighbour_ranking(torch.zeros(1))
    small, large = torch.zeros(1, 500, 3), torch.zeros(1, 20000, 3)
    assert not S.use_index("auto", rk, small, small)
    assert S.use_index("auto", rk, large, large)
    assert not S.use_index("auto", rk, torch.zeros(1, 20000, 8), torch.zeros(1, 20000, 8))
    assert not S.use_index("auto", rk, torch.zeros(1, 20000, 4), torch.zeros(1, 20000, 4))
    assert S.use_index("kd_tree", rk, small, small)
    assert not S.use_index("brute", rk, large, large)
    rl = Lorentz().neighbour_ranking(torch.zeros(1))  # the chart of D + 1 coordinates is D-dim
    assert S.use_index("auto", rl, torch.zeros(1, 20000, 4), torch.zeros(1, 20000, 4))
    # a 4-D chart: the tree from 32768 points only
    assert not S.use_index("auto", rl, torch.zeros(1, 20000, 5), torch.zeros(1, 20000, 5))
    assert S.use_index("auto", rl, torch.zeros(1, 40000, 5), torch.zeros(1, 40000, 5))


def test_bad_algorithm_and_a_model_without_a_chart() -> None:
    x = PoincareBall().expmap0(0.1 * torch.randn(20, 2))
    with pytest.raises(ValueError, match="algorithm must be one of"):
        knn(x, 2, manifold=PoincareBall(), algorithm="ball_tree")
    with pytest.raises(ValueError, match="algorithm must be one of"):
        knn_graph(x, 2, manifold=PoincareBall(), algorithm=None)

    class NoChart(NeighbourRanking):
        def operands(self, x, y, invalid=None):  # pragma: no cover - never searched
            raise AssertionError

        def distances(self, x, y, idx, aux):  # pragma: no cover
            raise AssertionError

    with pytest.raises(ValueError, match="kd_tree"):
        S.use_index("kd_tree", NoChart(None), x.unsqueeze(0), x.unsqueeze(0))
    assert not S.use_index("auto", NoChart(None), x.unsqueeze(0), x.unsqueeze(0))


def test_peak_memory_is_linear_in_the_points() -> None:
    """Peak RSS growth of one search of 30,000 points in 3-D in a fresh process: a few KB per
    point (its outputs and trees), where an (N, N) score matrix would be 3.6 GB."""
    code = textwrap.dedent(
        """
        import torch, hypergeo
        torch.manual_seed(0)
        x = hypergeo.PoincareBall().random_normal(30000, 3)
        def kib(key):
            with open("/proc/self/status") as f:
                return next(int(l.split()[1]) for l in f if l.startswith(key))
        hypergeo.knn_indices(x[:2000], 8, manifold=hypergeo.PoincareBall(), algorithm="kd_tree")
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        base = kib("VmRSS")
        hypergeo.knn_indices(x, 8, manifold=hypergeo.PoincareBall(), algorithm="kd_tree")
        print((kib("VmHWM") - base) / 1024)
        """
    )
    if not sys.platform.startswith("linux"):
        pytest.skip("reads /proc/self/status")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    growth = float(out.stdout.split()[-1])
    assert growth < 150, f"{growth:.0f} MiB"  # 5 KB per point
