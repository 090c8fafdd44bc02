"""torch's optimiser conventions on RiemannianAdam / RiemannianSGD: foreach, maximize, the
refused flags, schedulers, zero_grad, and the multi-tensor batching of small ball tensors."""

from __future__ import annotations

import pytest
import torch

import hypergeo
from hypergeo.optim import ManifoldParameter, RiemannianAdam, RiemannianSGD

F64 = torch.float64


def _mlp_run(opt_factory, steps: int = 6) -> torch.Tensor:
    torch.manual_seed(0)
    model = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.Tanh(), torch.nn.Linear(8, 1))
    model = model.double()
    data, target = torch.randn(16, 4, dtype=F64), torch.randn(16, 1, dtype=F64)
    opt = opt_factory(model.parameters())
    for _ in range(steps):
        opt.zero_grad()
        torch.nn.functional.mse_loss(model(data), target).backward()
        opt.step()
    return torch.cat([p.detach().flatten() for p in model.parameters()])


@pytest.mark.parametrize("foreach", [None, False, True])
@pytest.mark.parametrize("maximize", [False, True])
@pytest.mark.parametrize("amsgrad", [False, True])
def test_adam_flags_on_plain_tensors_are_torch_adam(foreach, maximize, amsgrad) -> None:
    kw = dict(lr=0.01, weight_decay=0.01, amsgrad=amsgrad, foreach=foreach, maximize=maximize)
    ours = _mlp_run(lambda p: RiemannianAdam(p, **kw))
    ref = _mlp_run(lambda p: torch.optim.Adam(p, **kw))
    torch.testing.assert_close(ours, ref, rtol=0, atol=0)  # torch's own implementation


@pytest.mark.parametrize("foreach", [None, False, True])
@pytest.mark.parametrize("maximize", [False, True])
def test_sgd_flags_on_plain_tensors_are_torch_sgd(foreach, maximize) -> None:
    kw = dict(lr=0.05, momentum=0.9, nesterov=True, foreach=foreach, maximize=maximize)
    ours = _mlp_run(lambda p: RiemannianSGD(p, **kw))
    ref = _mlp_run(lambda p: torch.optim.SGD(p, **kw))
    torch.testing.assert_close(ours, ref, rtol=0, atol=0)


@pytest.mark.parametrize("opt_cls", [RiemannianAdam, RiemannianSGD])
@pytest.mark.parametrize(
    ("flag", "value"), [("differentiable", True), ("capturable", True), ("fused", True)]
)
def test_unsupported_torch_flags_are_refused(opt_cls, flag, value) -> None:
    p = [torch.nn.Parameter(torch.zeros(2))]
    if opt_cls is RiemannianSGD and flag == "capturable":
        with pytest.raises(TypeError):  # torch.optim.SGD has no capturable either
            opt_cls(p, lr=0.1, **{flag: value})
        return
    with pytest.raises(ValueError, match=flag):
        opt_cls(p, lr=0.1, **{flag: value})
    with pytest.raises(ValueError, match=flag):  # per group too
        opt_cls([{"params": p, flag: value}], lr=0.1)


def test_bad_foreach_and_stabilize_are_refused() -> None:
    p = [torch.nn.Parameter(torch.zeros(2))]
    with pytest.raises(ValueError, match="foreach"):
        RiemannianAdam(p, foreach="yes")  # type: ignore[arg-type]
    for bad in (0, -2, 1.5, True):
        with pytest.raises(ValueError, match="stabilize"):
            RiemannianAdam(p, stabilize=bad)  # type: ignore[arg-type]


def _ball_problem(dtype=F64, c: float = 0.8):
    ball = hypergeo.PoincareBall(c)
    g = torch.Generator().manual_seed(4)
    target = ball.expmap0(0.5 * torch.randn(6, 3, generator=g, dtype=dtype))
    x0 = ball.expmap0(0.5 * torch.randn(6, 3, generator=g, dtype=dtype))
    return ball, target, x0


def test_maximize_on_the_ball_is_minimising_the_negation() -> None:
    ball, target, x0 = _ball_problem()
    runs = []
    for maximize in (False, True):
        x = ManifoldParameter(x0.clone(), ball)
        opt = RiemannianAdam([x], lr=0.05, weight_decay=0.01, maximize=maximize)
        for _ in range(8):
            opt.zero_grad()
            d2 = (ball.dist(x, target) ** 2).sum()
            (-d2 if maximize else d2).backward()
            opt.step()
        runs.append(x.detach().clone())
    torch.testing.assert_close(runs[0], runs[1], rtol=0, atol=1e-14)


def test_one_cycle_lr_cycles_betas_of_riemannian_adam() -> None:
    x = ManifoldParameter(torch.zeros(2, 2), hypergeo.PoincareBall())
    opt = RiemannianAdam([x], lr=0.1)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=0.1, total_steps=5)
    seen = []
    for _ in range(4):
        x.grad = torch.ones(2, 2)
        opt.step()
        sched.step()
        seen.append((opt.param_groups[0]["lr"], opt.param_groups[0]["betas"][0]))
    assert len({lr for lr, _ in seen}) == 4 and len({b for _, b in seen}) > 1


@pytest.mark.parametrize("opt_cls", [RiemannianAdam, RiemannianSGD])
def test_a_scheduler_drives_the_ball_step(opt_cls) -> None:
    # ExponentialLR on the optimiser = setting the same lr by hand before each step
    ball, target, x0 = _ball_problem()
    outs = []
    for manual in (False, True):
        x = ManifoldParameter(x0.clone(), ball)
        opt = opt_cls([x], lr=0.1)
        sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=0.7)
        for i in range(6):
            if manual:
                opt.param_groups[0]["lr"] = 0.1 * 0.7**i
            opt.zero_grad()
            (ball.dist(x, target) ** 2).sum().backward()
            opt.step()
            if not manual:
                sched.step()
        outs.append(x.detach().clone())
    torch.testing.assert_close(outs[0], outs[1], rtol=0, atol=1e-15)
    assert (outs[0] - x0).abs().max() > 0.01


@pytest.mark.parametrize("opt_cls", [RiemannianAdam, RiemannianSGD])
def test_zero_grad_sets_to_none_by_default(opt_cls) -> None:
    x = ManifoldParameter(torch.zeros(2, 2), hypergeo.PoincareBall())
    opt = opt_cls([x], lr=0.1)
    x.grad = torch.ones(2, 2)
    opt.step()
    opt.zero_grad()
    assert x.grad is None


def _mixed_group(dtype_b=torch.float32):
    g = torch.Generator().manual_seed(5)
    b1, b2 = hypergeo.PoincareBall(0.5), hypergeo.PoincareBall(2.0)
    b3 = hypergeo.PoincareBall(1.3, learnable=True).double()
    shapes = [
        (b1, (7, 3), F64),
        (b1, (3,), F64),
        (b2, (4, 2, 3), F64),
        (b1, (5, 3), dtype_b),
        (b2, (2, 4), F64),
        (b3, (6, 3), F64),
        (b1, (200, 3), F64),
    ]
    params = [
        ManifoldParameter(b.expmap0(0.7 * torch.randn(*s, generator=g, dtype=dt)), b)
        for b, s, dt in shapes
    ]
    targets = [
        b.expmap0(0.7 * torch.randn(*p.shape, generator=g, dtype=p.dtype)).detach()
        for (b, _, _), p in zip(shapes, params, strict=True)
    ]
    return [b for b, _, _ in shapes], params, targets


@pytest.mark.parametrize("opt_cls", [RiemannianAdam, RiemannianSGD])
def test_batched_small_ball_tensors_equal_one_at_a_time(opt_cls) -> None:
    runs = []
    for foreach in (None, False):
        balls, params, targets = _mixed_group()
        kw = dict(lr=0.05, foreach=foreach)
        if opt_cls is RiemannianSGD:
            kw["momentum"] = 0.9
        else:
            kw["amsgrad"] = True
        opt = opt_cls(params, **kw)
        for step in range(5):
            opt.zero_grad()
            loss = sum(
                (b.dist(p, t) ** 2).sum() for b, p, t in zip(balls, params, targets, strict=True)
            )
            loss.backward()
            if step == 2:
                params[1].grad = None  # a tensor without gradient mid-way: its step lags
            opt.step()
        runs.append([p.detach().clone() for p in params])
    for a, b in zip(*runs, strict=True):
        tol = 1e-6 if a.dtype == torch.float32 else 1e-13
        torch.testing.assert_close(a, b, rtol=0, atol=tol)


def test_state_layout_of_ball_and_plain_tensors() -> None:
    x = ManifoldParameter(torch.zeros(4, 3), hypergeo.PoincareBall())
    w = torch.nn.Parameter(torch.zeros(5))
    opt = RiemannianAdam([x, w], amsgrad=True)
    x.grad, w.grad = torch.ones(4, 3), torch.ones(5)
    opt.step()
    sx, sw = opt.state[x], opt.state[w]
    assert sx["exp_avg"].shape == (4, 3) and sx["exp_avg_sq"].shape == (4, 1)
    assert sx["max_exp_avg_sq"].shape == (4, 1)
    assert sw["exp_avg_sq"].shape == (5,)
    for s in (sx, sw):  # torch's layout: a 0-d float32 tensor on the CPU
        assert torch.is_tensor(s["step"]) and s["step"].dtype == torch.float32
        assert float(s["step"]) == 1.0


@pytest.mark.parametrize("c", [1.0, 0.8])
@pytest.mark.parametrize("update", ["expmap", "retr"])
def test_fused_path_equals_the_generic_path_in_training(c: float, update: str) -> None:
    # a non-contiguous ball parameter takes the generic path (one tensor at a time)
    ball, target, x0 = _ball_problem(c=c)
    outs = []
    for transpose in (False, True):
        data = x0.t().contiguous().t() if transpose else x0.clone()
        x = ManifoldParameter(data, ball)
        assert x.is_contiguous() is not transpose
        opt = RiemannianAdam([x], lr=0.05, update=update)
        for _ in range(5):
            opt.zero_grad()
            (ball.dist(x, target) ** 2).sum().backward()
            opt.step()
        outs.append(x.detach().clone())
    torch.testing.assert_close(outs[0], outs[1], rtol=0, atol=1e-13)
    assert (outs[0] - x0).abs().max() > 0.05


@pytest.mark.parametrize("opt_cls", [RiemannianAdam, RiemannianSGD])
def test_flat_manifold_parameters_take_torchs_step(opt_cls) -> None:
    g = torch.Generator().manual_seed(7)
    data = torch.randn(5, 3, generator=g, dtype=F64)
    grads = [torch.randn(5, 3, generator=g, dtype=F64) for _ in range(4)]
    e = ManifoldParameter(data.clone(), hypergeo.Euclidean())
    w = torch.nn.Parameter(data.clone())
    ours = opt_cls([e], lr=0.1, momentum=0.9) if opt_cls is RiemannianSGD else opt_cls([e], lr=0.1)
    ref_cls = torch.optim.SGD if opt_cls is RiemannianSGD else torch.optim.Adam
    ref = ref_cls([w], lr=0.1, momentum=0.9) if opt_cls is RiemannianSGD else ref_cls([w], lr=0.1)
    for grad in grads:
        e.grad, w.grad = grad.clone(), grad.clone()
        ours.step()
        ref.step()
    assert torch.equal(e.detach(), w.detach())
