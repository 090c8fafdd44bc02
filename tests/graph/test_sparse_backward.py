"""The sparse neighbourhood sums' own backward (:mod:`hypergeo.graph.sparse_sum`): gradients
equal the gather + sum reference, to any order, with the transposed matrix built once per
neighbourhood object."""

from __future__ import annotations

import pytest
import torch
from torch.autograd import gradcheck, gradgradcheck

from hypergeo.graph import sparse_sum
from hypergeo.graph.gather import knn_gather
from hypergeo.graph.neighbourhoods import DenseNeighbourhoods, EdgeList, neighbour_sum
from hypergeo.graph.sparse_sum import CSRSum

F64 = torch.float64
# float64 sums of at most ~10 O(1) terms in another order: error <= ~10 eps * 10 << 1e-12
TOL = {"rtol": 1e-12, "atol": 1e-12}


@pytest.fixture(autouse=True)
def _one_thread():
    """One intra-op thread: the checks run the tiny sparse product hundreds of times, and on a
    loaded box the multithreaded CSR kernel spends milliseconds per call waiting on its
    threads (seconds per gradgradcheck). The results do not depend on it."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _gen(seed: int = 0) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _edges(g: torch.Generator) -> tuple[torch.Tensor, torch.Tensor, int, int]:
    """Unsorted edges with repeats, targets 0 and 6 without in-edges, sources 3 and 7 unused."""
    src = torch.tensor([5, 0, 2, 2, 1, 8, 4, 0, 2, 6, 5, 1])
    dst = torch.tensor([4, 2, 1, 1, 5, 3, 2, 7, 8, 1, 4, 3])
    return src, dst, 9, 9


def _edge_reference(values, src, dst, n, w):
    per_edge = values.index_select(-2, src)
    if w is not None:
        per_edge = per_edge * w.unsqueeze(-1)
    out = per_edge.new_zeros(*per_edge.shape[:-2], n, per_edge.shape[-1])
    return out.index_add(-2, dst, per_edge)


def _dense_reference(values, idx, w):
    gathered = knn_gather(values, idx)
    return gathered.sum(-2) if w is None else (w.unsqueeze(-1) * gathered).sum(-2)


def _grads(out, values, g):
    return torch.autograd.grad(out, values, g)[0]


@pytest.mark.parametrize("weighted", [False, True])
@pytest.mark.parametrize("lead", [(), (2,), (2, 3)])
def test_edge_list_gradient_equals_gather_sum(weighted, lead) -> None:
    g = _gen(1)
    src, dst, n, m = _edges(g)
    w = torch.rand(src.numel(), generator=g, dtype=F64) if weighted else None
    x = torch.randn(*lead, m, 4, generator=g, dtype=F64, requires_grad=True)
    graph = EdgeList(src, dst, n, w)
    got = graph.sum(x, w)
    ref = _edge_reference(x, src, dst, n, w)
    torch.testing.assert_close(got, ref, **TOL)
    up = torch.randn(got.shape, generator=g, dtype=F64)
    torch.testing.assert_close(_grads(got, x, up), _grads(ref, x, up), **TOL)
    assert graph._matrix(m).transpose_built  # the sparse backward ran, not the fallback


@pytest.mark.parametrize("weighted", [False, True])
@pytest.mark.parametrize(
    ("x_lead", "idx_lead"), [((), ()), ((3,), ()), ((3,), (3,)), ((2, 3), (3,)), ((), (2,))]
)
def test_dense_gradient_equals_gather_sum(weighted, x_lead, idx_lead) -> None:
    g = _gen(2)
    M, N, k = 7, 5, 4
    idx = torch.randint(0, M, (*idx_lead, N, k), generator=g)  # unsorted, repeats
    idx[..., 0, :] = 3  # one row of one repeated column
    w = torch.rand(*idx_lead, N, k, generator=g, dtype=F64) if weighted else None
    x = torch.randn(*x_lead, M, 3, generator=g, dtype=F64, requires_grad=True)
    nb = DenseNeighbourhoods(idx, w)
    got = nb.sum(x, w)
    ref = _dense_reference(x, idx, w)
    torch.testing.assert_close(got, ref, **TOL)
    up = torch.randn(got.shape, generator=g, dtype=F64)
    torch.testing.assert_close(_grads(got, x, up), _grads(ref, x, up), **TOL)
    (op,) = nb._ops.values()
    assert op.transpose_built


def test_unused_points_and_empty_targets_get_zeros() -> None:
    g = _gen(3)
    src, dst, n, m = _edges(g)
    x = torch.randn(m, 2, generator=g, dtype=F64, requires_grad=True)
    out = EdgeList(src, dst, n, None).sum(x, None)
    assert torch.equal(out[[0, 6]], torch.zeros(2, 2, dtype=F64))
    (gx,) = torch.autograd.grad(out, x, torch.ones_like(out))
    assert torch.equal(gx[[3, 7]], torch.zeros(2, 2, dtype=F64))
    # out-degrees: source j's gradient is the number of its edges
    torch.testing.assert_close(gx[:, 0], torch.bincount(src, minlength=m).to(F64), **TOL)


def test_no_edges_and_no_points() -> None:
    e = torch.zeros(0, dtype=torch.int64)
    x = torch.randn(4, 3, dtype=F64, requires_grad=True)
    out = EdgeList(e, e, 5, None).sum(x, None)
    assert torch.equal(out, torch.zeros(5, 3, dtype=F64))
    (gx,) = torch.autograd.grad(out.sum(), x)
    assert torch.equal(gx, torch.zeros_like(x))
    x0 = torch.zeros(0, 3, dtype=F64, requires_grad=True)
    out0 = EdgeList(e, e, 2, None).sum(x0, None)
    assert out0.shape == (2, 3)
    (g0,) = torch.autograd.grad(out0.sum(), x0)
    assert g0.shape == (0, 3)


@pytest.mark.parametrize("weighted", [False, True])
@pytest.mark.parametrize("lead", [(), (2,)])
def test_gradcheck_and_gradgradcheck_edge_list(weighted, lead) -> None:
    g = _gen(4)
    src, dst, n, m = _edges(g)
    w = torch.rand(src.numel(), generator=g, dtype=F64) if weighted else None
    graph = EdgeList(src, dst, n, w)
    x = torch.randn(*lead, m, 2, generator=g, dtype=F64, requires_grad=True)

    def f(v):  # nonlinear around the linear sum, so the second derivative is not zero
        return graph.sum(v, w).sin()

    assert gradcheck(f, (x,))
    assert gradgradcheck(f, (x,))


@pytest.mark.parametrize("weighted", [False, True])
@pytest.mark.parametrize("lead", [(), (2,)])
def test_gradcheck_and_gradgradcheck_dense(weighted, lead) -> None:
    g = _gen(5)
    idx = torch.randint(0, 6, (*lead, 5, 3), generator=g)
    w = torch.rand(*lead, 5, 3, generator=g, dtype=F64) if weighted else None
    nb = DenseNeighbourhoods(idx, w)
    x = torch.randn(*lead, 6, 2, generator=g, dtype=F64, requires_grad=True)

    def f(v):
        return nb.sum(v, w).sin()

    assert gradcheck(f, (x,))
    assert gradgradcheck(f, (x,))


def test_double_backward_equals_reference() -> None:
    """``create_graph=True``: the Hessian-vector product through the sparse backward."""
    g = _gen(6)
    src, dst, n, m = _edges(g)
    w = torch.rand(src.numel(), generator=g, dtype=F64)
    x = torch.randn(m, 3, generator=g, dtype=F64, requires_grad=True)
    v = torch.randn(m, 3, generator=g, dtype=F64)
    hv = []
    for f in (
        lambda t: EdgeList(src, dst, n, w).sum(t, w),
        lambda t: _edge_reference(t, src, dst, n, w),
    ):
        (gx,) = torch.autograd.grad(f(x).pow(3).sum(), x, create_graph=True)
        hv.append(torch.autograd.grad(gx, x, v)[0])
    torch.testing.assert_close(hv[0], hv[1], **TOL)


def test_cached_graph_builds_its_transpose_once(monkeypatch) -> None:
    """Two forward + backward passes on one edge list (a layer's ``cached=True`` graph) build
    the transposed pattern once (and the forward one from the edge list's CSR order)."""
    calls = []
    real = sparse_sum._pattern

    def counting(*args):
        calls.append(args)
        return real(*args)

    monkeypatch.setattr(sparse_sum, "_pattern", counting)
    g = _gen(7)
    src, dst, n, m = _edges(g)
    graph = EdgeList(src, dst, n, None)
    grads = []
    for _ in range(2):
        x = torch.randn(m, 2, generator=g, dtype=F64, requires_grad=True)
        graph.sum(x, None).sum().backward()
        grads.append(x.grad)
        assert len(calls) == 1
    torch.testing.assert_close(grads[0], grads[1], **TOL)  # same graph, same gradient
    # a reweighted copy shares the matrices
    w = torch.rand(src.numel(), generator=g, dtype=F64)
    x = torch.randn(m, 2, generator=g, dtype=F64, requires_grad=True)
    graph.reweighted(w).sum(x, w).sum().backward()
    assert len(calls) == 1
    nb = DenseNeighbourhoods(torch.randint(0, 5, (4, 3), generator=g), None)
    for _ in range(2):
        x = torch.randn(5, 2, generator=g, dtype=F64, requires_grad=True)
        nb.sum(x, None).sum().backward()
    assert len(calls) == 2


def test_batched_edge_weights_take_the_gather_path() -> None:
    """Per-batch edge weights ``(B, E)`` (no single matrix): gather + ``index_add``."""
    g = _gen(8)
    src, dst, n, m = _edges(g)
    w = torch.rand(2, src.numel(), generator=g, dtype=F64)
    x = torch.randn(2, m, 3, generator=g, dtype=F64)
    got = EdgeList(src, dst, n, w).sum(x, w)
    torch.testing.assert_close(got, _edge_reference(x, src, dst, n, w), **TOL)


def test_neighbour_sum_reuses_a_given_cache() -> None:
    g = _gen(9)
    idx = torch.randint(0, 6, (5, 3), generator=g)
    x = torch.randn(2, 6, 4, generator=g, dtype=F64)
    cache: dict = {}
    a = neighbour_sum(x, idx, None, cache=cache)
    (op,) = cache.values()
    b = neighbour_sum(x + 1, idx, None, cache=cache)
    assert list(cache.values()) == [op]
    torch.testing.assert_close(b - a, neighbour_sum(torch.ones_like(x), idx, None), **TOL)


def test_csr_sum_learned_values() -> None:
    """Entry values that require grad: ``d out / d vals[e] = <g[rows[e]], dense[cols[e]]>``,
    also through the transposed product (double backward)."""
    g = _gen(10)
    src, dst, n, m = _edges(g)
    op = CSRSum(dst, src, (n, m))
    vals = torch.rand(src.numel(), generator=g, dtype=F64, requires_grad=True)
    x = torch.randn(m, 2, generator=g, dtype=F64, requires_grad=True)
    got = op(x, vals)
    torch.testing.assert_close(got, _edge_reference(x, src, dst, n, vals), **TOL)

    def f(d, v):
        return op(d, v).sin()

    assert gradcheck(f, (x, vals))
    assert gradgradcheck(f, (x, vals))


def test_csr_sum_rejects_rows_none_without_grouped_pattern() -> None:
    with pytest.raises(ValueError, match="rows may be None"):
        CSRSum(None, torch.zeros(3, dtype=torch.int64), (2, 2))


@pytest.mark.parametrize("n", [1, 7, 2**16, 2**16 + 1, 3 * 10**6])
def test_group_order_is_the_stable_argsort(n) -> None:
    g = _gen(11)
    keys = torch.randint(0, n, (5000,), generator=g)
    keys[:50] = n - 1  # the largest key, repeated
    order = sparse_sum.group_order(keys, n)
    assert order.dtype == torch.int64
    assert torch.equal(order, torch.argsort(keys, stable=True))
