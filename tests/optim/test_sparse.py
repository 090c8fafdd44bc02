"""Sparse (COO) gradients, as ``nn.Embedding(sparse=True)`` gives: only the touched rows (and
their moments) change; equal to geoopt's sparse optimisers on the ball and to
``torch.optim.SparseAdam`` / ``torch.optim.SGD`` on plain tables."""

from __future__ import annotations

import math

import geoopt
import pytest
import torch
import torch.nn.functional as F

import hypergeo
from hypergeo.optim import ManifoldParameter, RiemannianAdam, RiemannianSGD

F64 = torch.float64
C = 0.7
BATCHES = [torch.tensor(b) for b in ([0, 3, 3, 7], [1, 2, 3], [7, 8, 0, 0, 9], [4], [3, 5, 6])]


def _table(n: int = 12, d: int = 3) -> torch.Tensor:
    g = torch.Generator().manual_seed(0)
    return hypergeo.poincare.expmap0(0.6 * torch.randn(n, d, generator=g, dtype=F64), c=C)


def _targets(d: int = 3) -> torch.Tensor:
    g = torch.Generator().manual_seed(1)
    return hypergeo.poincare.expmap0(
        0.6 * torch.randn(len(BATCHES), 5, d, generator=g, dtype=F64), c=C
    )


def _train(table: torch.Tensor, opt: torch.optim.Optimizer, dist, steps: int = 5) -> list:
    targets = _targets(table.shape[-1])
    out = []
    for t in range(steps):
        opt.zero_grad()
        idx = BATCHES[t]
        rows = F.embedding(idx, table, sparse=True)
        (dist(rows, targets[t, : len(idx)]) ** 2).sum().backward()
        assert table.grad.is_sparse
        opt.step()
        out.append(table.detach().clone().as_subclass(torch.Tensor))
    return out


def _geoopt_ball() -> geoopt.PoincareBall:
    ball = geoopt.PoincareBall(c=C).to(F64)
    with torch.no_grad():
        ball.isp_c.copy_(torch.tensor(math.log(math.expm1(C)), dtype=F64))
    return ball


@pytest.mark.parametrize("update", ["expmap", "retr"])
def test_sparse_adam_on_the_ball_equals_geoopt_sparse_adam(update: str) -> None:
    ball = hypergeo.PoincareBall(C)
    x = ManifoldParameter(_table(), ball)
    ours = _train(x, RiemannianAdam([x], lr=0.05, update=update), ball.dist)
    gb = _geoopt_ball()
    if update == "expmap":
        gb.retr_transp = gb.expmap_transp
    y = geoopt.ManifoldParameter(_table(), manifold=gb)
    theirs = _train(y, geoopt.optim.SparseRiemannianAdam([y], lr=0.05), gb.dist)
    for a, b in zip(ours, theirs, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-12)
    touched = torch.unique(torch.cat(BATCHES))
    untouched = torch.ones(12, dtype=torch.bool)
    untouched[touched] = False
    assert torch.equal(ours[-1][untouched], _table()[untouched])  # bitwise untouched
    assert (ours[-1][touched] - _table()[touched]).abs().amax(-1).min() > 1e-4


def test_sparse_rows_are_the_dense_step_of_those_rows() -> None:
    # One step from a fresh state: the sparse step on rows R equals the dense step of a
    # parameter holding just those rows, and leaves the moments of the others at zero.
    ball = hypergeo.PoincareBall(C)
    idx = torch.tensor([5, 1, 5, 9])
    x = ManifoldParameter(_table(), ball)
    opt = RiemannianAdam([x], lr=0.05, amsgrad=True, weight_decay=0.1)
    target = _targets()[0, :4]
    (ball.dist(F.embedding(idx, x, sparse=True), target) ** 2).sum().backward()
    opt.step()
    rows = torch.tensor([1, 5, 9])
    sub = ManifoldParameter(_table()[rows], ball)
    sub_opt = RiemannianAdam([sub], lr=0.05, amsgrad=True, weight_decay=0.1)
    (ball.dist(sub[torch.tensor([1, 0, 1, 2])], target) ** 2).sum().backward()
    sub_opt.step()
    torch.testing.assert_close(x.detach()[rows], sub.detach(), rtol=0, atol=1e-14)
    torch.testing.assert_close(opt.state[x]["exp_avg"][rows], sub_opt.state[sub]["exp_avg"])
    others = torch.tensor([0, 2, 3, 4, 6, 7, 8, 10, 11])
    assert not opt.state[x]["exp_avg"][others].any()
    assert not opt.state[x]["exp_avg_sq"][others].any()


def test_sparse_adam_on_a_plain_table_is_sparse_adam() -> None:
    def run(make):
        emb = torch.nn.Embedding(12, 3, sparse=True).double()
        with torch.no_grad():
            emb.weight.copy_(_table())
        return _train(emb.weight, make([emb.weight]), lambda a, b: (a - b).norm(dim=-1))

    # torch.optim.SparseAdam adds eps to sqrt(v), Adam to sqrt(v / bc2): equal as eps -> 0
    ours = run(lambda p: RiemannianAdam(p, lr=0.05, eps=0.0))
    ref = run(lambda p: torch.optim.SparseAdam(p, lr=0.05, eps=1e-300))
    for a, b in zip(ours, ref, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-13)


@pytest.mark.parametrize("momentum", [0.0, 0.9])
def test_sparse_sgd_on_a_plain_table_is_torch_sgd(momentum: float) -> None:
    def run(make):
        w = torch.nn.Parameter(_table())
        return _train(w, make([w]), lambda a, b: (a - b).norm(dim=-1))

    ours = run(lambda p: RiemannianSGD(p, lr=0.05, momentum=momentum))
    ref = run(lambda p: torch.optim.SGD(p, lr=0.05, momentum=momentum))
    for a, b in zip(ours, ref, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


@pytest.mark.parametrize("update", ["expmap", "retr"])
def test_sparse_sgd_on_the_ball(update: str) -> None:
    ball = hypergeo.PoincareBall(C)
    # without momentum: exactly the dense step (untouched rows have zero gradient)
    x = ManifoldParameter(_table(), ball)
    sparse = _train(x, RiemannianSGD([x], lr=0.05, update=update), ball.dist)
    y = ManifoldParameter(_table(), ball)
    opt = RiemannianSGD([y], lr=0.05, update=update)
    targets = _targets()
    for t in range(5):
        opt.zero_grad()
        (ball.dist(y[BATCHES[t]], targets[t, : len(BATCHES[t])]) ** 2).sum().backward()
        opt.step()
        torch.testing.assert_close(sparse[t], y.detach(), rtol=0, atol=1e-14)
    # with momentum: geoopt's SparseRiemannianSGD (lazy rows), its buffer seeded at zero
    x = ManifoldParameter(_table(), ball)
    ours = _train(x, RiemannianSGD([x], lr=0.05, momentum=0.9, update=update), ball.dist)
    gb = _geoopt_ball()
    if update == "expmap":
        gb.retr_transp = gb.expmap_transp
    z = geoopt.ManifoldParameter(_table(), manifold=gb)
    gopt = geoopt.optim.SparseRiemannianSGD([z], lr=0.05, momentum=0.9)
    gopt.state[z]["momentum_buffer"] = torch.zeros_like(z)
    theirs = _train(z, gopt, gb.dist)
    for a, b in zip(ours, theirs, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=1e-12)


def test_fully_sparse_gradient_of_a_ball_parameter_is_refused() -> None:
    x = ManifoldParameter(_table(), hypergeo.PoincareBall(C))
    opt = RiemannianAdam([x], lr=0.1)
    x.grad = torch.sparse_coo_tensor(
        torch.tensor([[0, 1], [2, 0]]), torch.ones(2, dtype=F64), x.shape, check_invariants=True
    )
    with pytest.raises(ValueError, match="manifold \\(last\\) axis"):
        opt.step()
    assert torch.equal(x.detach(), _table())
