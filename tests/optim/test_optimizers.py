"""RiemannianAdam / RiemannianSGD: geoopt trajectories, torch equivalence, ball, convergence."""

from __future__ import annotations

import copy
import io
import math
import pickle

import geoopt
import pytest
import torch

import hypergeo
from hypergeo import poincare
from hypergeo.optim import ManifoldParameter, RiemannianAdam, RiemannianSGD

C = 0.7
STEPS = 40


def _targets() -> torch.Tensor:
    g = torch.Generator().manual_seed(0)
    v = torch.randn(5, 3, 4, generator=g, dtype=torch.float64) * 0.6
    return poincare.expmap0(v, c=C)


def _loss(x: torch.Tensor, w: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    # Squared geodesic distances of 3 ball points to 5 targets each, plus a Euclidean term
    # coupling the plain parameter w to the points (so both kinds move together).
    d = poincare.dist(x.unsqueeze(0), targets, c=C)
    return (d**2).sum() + ((w - x.detach().sum(0)) ** 2).sum() + (w**4).sum()


def _init() -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(1)
    x0 = poincare.expmap0(torch.randn(3, 4, generator=g, dtype=torch.float64), c=C)
    w0 = torch.randn(4, generator=g, dtype=torch.float64)
    return x0, w0


def _run_ours(opt_cls, kwargs, steps=STEPS):
    targets = _targets()
    x0, w0 = _init()
    x = ManifoldParameter(x0.clone(), hypergeo.PoincareBall(c=C))
    w = torch.nn.Parameter(w0.clone())
    opt = opt_cls([x, w], **kwargs)
    traj = []
    for _ in range(steps):
        opt.zero_grad()
        _loss(x, w, targets).backward()
        opt.step()
        traj.append((x.detach().clone(), w.detach().clone()))
    return traj


def _geoopt_ball(c: float) -> geoopt.PoincareBall:
    # geoopt stores c as a float32 inverse softplus (k = -0.69999999 for c = 0.7); set it in
    # float64 so that both libraries work on the same ball.
    ball = geoopt.PoincareBall(c=c).to(torch.float64)
    with torch.no_grad():
        ball.isp_c.copy_(torch.tensor(math.log(math.expm1(c)), dtype=torch.float64))
    assert abs(float(ball.c) - c) < 1e-15
    return ball


def _run_geoopt(opt_cls, kwargs, update, steps=STEPS, seed_zero_buffer=False):
    targets = _targets()
    x0, w0 = _init()
    ball = _geoopt_ball(C)
    if update == "expmap":  # geoopt's optimisers always retract; point them at expmap instead
        ball.retr = ball.expmap
        ball.retr_transp = ball.expmap_transp
    x = geoopt.ManifoldParameter(x0.clone(), manifold=ball)
    w = torch.nn.Parameter(w0.clone())
    opt = opt_cls([x, w], **kwargs)
    if seed_zero_buffer:
        # geoopt initialises the momentum buffer with the *Euclidean* gradient and then also
        # adds the Riemannian one on the first step; torch.optim.SGD (and hypergeo) start from
        # the first gradient. A zero buffer makes geoopt's first step the torch one.
        for p in (x, w):
            opt.state[p]["momentum_buffer"] = torch.zeros_like(p)
    traj = []
    for _ in range(steps):
        opt.zero_grad()
        _loss(x, w, targets).backward()
        opt.step()
        traj.append((x.detach().clone().as_subclass(torch.Tensor), w.detach().clone()))
    return traj


def _assert_same(ours, theirs, tol=1e-10):
    assert len(ours) == len(theirs)
    # The comparison is only apples to apples away from geoopt's projection margin (1e-5).
    assert max(float(x.norm(dim=-1).max()) * C**0.5 for x, _ in ours) < 1 - 1e-4
    for t, ((xa, wa), (xb, wb)) in enumerate(zip(ours, theirs, strict=True)):
        assert (xa - xb).abs().max() < tol, f"ball point differs at step {t}"
        assert (wa - wb).abs().max() < tol, f"plain parameter differs at step {t}"


@pytest.mark.parametrize("update", ["expmap", "retr"])
@pytest.mark.parametrize("amsgrad", [False, True])
@pytest.mark.parametrize("weight_decay", [0.0, 0.1])
def test_adam_matches_geoopt(update: str, amsgrad: bool, weight_decay: float) -> None:
    kw = dict(lr=0.05, betas=(0.8, 0.95), eps=1e-8, weight_decay=weight_decay, amsgrad=amsgrad)
    ours = _run_ours(RiemannianAdam, dict(kw, update=update))
    theirs = _run_geoopt(geoopt.optim.RiemannianAdam, kw, update)
    _assert_same(ours, theirs)
    # the trajectory actually moved (the comparison is not between two frozen points)
    assert (ours[-1][0] - _init()[0]).abs().max() > 0.05


@pytest.mark.parametrize("update", ["expmap", "retr"])
@pytest.mark.parametrize(
    ("momentum", "nesterov", "weight_decay"),
    [(0.0, False, 0.0), (0.0, False, 0.05), (0.9, False, 0.0), (0.8, True, 0.05)],
)
def test_sgd_matches_geoopt(update: str, momentum: float, nesterov: bool, weight_decay: float):
    kw = dict(lr=0.01, momentum=momentum, nesterov=nesterov, weight_decay=weight_decay)
    ours = _run_ours(RiemannianSGD, dict(kw, update=update))
    theirs = _run_geoopt(geoopt.optim.RiemannianSGD, kw, update, seed_zero_buffer=momentum > 0)
    _assert_same(ours, theirs)
    assert (ours[-1][0] - _init()[0]).abs().max() > 0.05


def test_geoopt_quirk_first_momentum_step_differs() -> None:
    # Documents why the comparison above seeds geoopt's buffer: unseeded, geoopt's first
    # momentum step uses (momentum * egrad + rgrad), which is not torch.optim.SGD.
    kw = dict(lr=0.02, momentum=0.9)
    ours = _run_ours(RiemannianSGD, kw, steps=1)
    theirs = _run_geoopt(geoopt.optim.RiemannianSGD, kw, "expmap", steps=1)
    assert (ours[0][1] - theirs[0][1]).abs().max() > 1e-6


def _plain_problem(opt_factory, steps=25):
    torch.manual_seed(0)
    model = torch.nn.Sequential(torch.nn.Linear(4, 8), torch.nn.Tanh(), torch.nn.Linear(8, 1))
    model = model.double()
    data = torch.randn(16, 4, dtype=torch.float64)
    target = torch.randn(16, 1, dtype=torch.float64)
    opt = opt_factory(model.parameters())
    for _ in range(steps):
        opt.zero_grad()
        torch.nn.functional.mse_loss(model(data), target).backward()
        opt.step()
    return torch.cat([p.detach().flatten() for p in model.parameters()])


@pytest.mark.parametrize("amsgrad", [False, True])
def test_adam_on_plain_parameters_is_torch_adam(amsgrad: bool) -> None:
    kw = dict(lr=0.01, betas=(0.9, 0.99), eps=1e-7, weight_decay=0.01, amsgrad=amsgrad)
    ours = _plain_problem(lambda p: RiemannianAdam(p, **kw))
    ref = _plain_problem(lambda p: torch.optim.Adam(p, foreach=False, **kw))
    torch.testing.assert_close(ours, ref, rtol=0, atol=1e-14)


@pytest.mark.parametrize(
    ("momentum", "dampening", "nesterov"), [(0.0, 0.0, False), (0.9, 0.1, False), (0.9, 0.0, True)]
)
def test_sgd_on_plain_parameters_is_torch_sgd(momentum, dampening, nesterov) -> None:
    kw = dict(lr=0.05, momentum=momentum, dampening=dampening, nesterov=nesterov, weight_decay=0.01)
    ours = _plain_problem(lambda p: RiemannianSGD(p, **kw))
    ref = _plain_problem(lambda p: torch.optim.SGD(p, foreach=False, **kw))
    torch.testing.assert_close(ours, ref, rtol=0, atol=1e-14)


def _frechet_problem(dtype):
    # Targets symmetric about the origin, then Möbius-translated by m: by isometry their
    # Fréchet mean (argmin sum d(x, p_i)^2) is exactly m.
    m = torch.tensor([0.3, -0.5, 0.2], dtype=dtype)
    v = 0.4 * torch.cat([torch.eye(3, dtype=dtype), -torch.eye(3, dtype=dtype)])
    targets = poincare.mobius_add(m.expand_as(v), poincare.expmap0(v, c=C), c=C)
    return m, targets


@pytest.mark.parametrize("update", ["expmap", "retr"])
def test_rsgd_converges_to_frechet_mean(update: str) -> None:
    m, targets = _frechet_problem(torch.float64)
    x = ManifoldParameter(
        torch.tensor([-0.4, 0.4, 0.3], dtype=torch.float64), hypergeo.PoincareBall(c=C)
    )
    # grad_R sum d^2 = -2 sum log_x p_i, so lr = 1/(2n) is the Karcher flow.
    opt = RiemannianSGD([x], lr=1.0 / (2 * len(targets)), update=update)
    for _ in range(60):
        opt.zero_grad()
        (poincare.dist(x, targets, c=C) ** 2).sum().backward()
        opt.step()
    assert float(poincare.dist(x.detach(), m, c=C)) < 1e-8


def test_radam_converges_to_frechet_mean() -> None:
    m, targets = _frechet_problem(torch.float64)
    x = ManifoldParameter(
        torch.tensor([-0.4, 0.4, 0.3], dtype=torch.float64), hypergeo.PoincareBall(c=C)
    )
    opt = RiemannianAdam([x], lr=0.1)
    sched = torch.optim.lr_scheduler.ExponentialLR(opt, gamma=0.99)
    for _ in range(300):
        opt.zero_grad()
        (poincare.dist(x, targets, c=C) ** 2).sum().backward()
        opt.step()
        sched.step()
    assert float(poincare.dist(x.detach(), m, c=C)) < 1e-4


@pytest.mark.parametrize("opt_cls", [RiemannianAdam, RiemannianSGD])
@pytest.mark.parametrize("update", ["expmap", "retr"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_points_stay_inside_the_ball(opt_cls, update, dtype) -> None:
    ball = hypergeo.PoincareBall(c=2.0)
    x = ManifoldParameter(poincare.expmap0(torch.randn(8, 3, dtype=dtype), c=2.0), ball)
    opt = opt_cls([x], lr=5.0, update=update)
    for _ in range(30):  # push every point towards the boundary with huge steps
        opt.zero_grad()
        (-ball.dist(x, torch.zeros_like(x))).sum().backward()
        opt.step()
        xd = x.detach()
        assert torch.isfinite(xd).all()
        radius = torch.tensor(2.0, dtype=dtype).sqrt() * xd.norm(dim=-1)  # in the dtype
        # hypergeo.poincare.project clamps to s|x| = 1 - eps, which the rescale can round to
        # 1.0 (reported to the core owner); the guarantee relied on is: never beyond it, and
        # every quantity at the point stays finite.
        assert bool((radius <= 1).all()), float(radius.max())
        assert torch.isfinite(ball.dist(xd, torch.zeros_like(xd))).all()


def _train(opt, x, w, targets, steps):
    for _ in range(steps):
        opt.zero_grad()
        _loss(x, w, targets).backward()
        opt.step()


@pytest.mark.parametrize("opt_cls", [RiemannianAdam, RiemannianSGD])
def test_state_dict_round_trip_continues_identically(opt_cls) -> None:
    targets = _targets()
    x0, w0 = _init()
    kw = dict(lr=0.02, momentum=0.9) if opt_cls is RiemannianSGD else dict(lr=0.02, amsgrad=True)
    x = ManifoldParameter(x0.clone(), hypergeo.PoincareBall(c=C))
    w = torch.nn.Parameter(w0.clone())
    opt = opt_cls([x, w], **kw)
    _train(opt, x, w, targets, 5)
    buf = io.BytesIO()
    torch.save({"opt": opt.state_dict(), "x": x.detach(), "w": w.detach()}, buf)
    _train(opt, x, w, targets, 5)

    buf.seek(0)
    saved = torch.load(buf)  # weights_only: the state holds plain tensors and numbers
    x2 = ManifoldParameter(saved["x"], hypergeo.PoincareBall(c=C))
    w2 = torch.nn.Parameter(saved["w"])
    opt2 = opt_cls([x2, w2], **kw)
    opt2.load_state_dict(saved["opt"])
    _train(opt2, x2, w2, targets, 5)
    assert torch.equal(x2.detach(), x.detach())
    assert torch.equal(w2.detach(), w.detach())


def test_learnable_curvature_is_a_plain_parameter() -> None:
    ball = hypergeo.PoincareBall(c=0.7, learnable=True)
    x = ManifoldParameter(torch.tensor([[0.1, 0.2]]), ball)
    opt = RiemannianAdam([x, *ball.parameters()], lr=0.01)
    opt.zero_grad()
    ball.dist(x, torch.zeros_like(x)).sum().backward()
    raw_before = ball.raw_c.detach().clone()
    opt.step()
    # first Adam step moves a plain parameter by lr * sign(grad)
    assert torch.allclose((ball.raw_c.detach() - raw_before).abs(), torch.tensor(0.01), atol=1e-6)


def test_manifold_parameter_survives_copies() -> None:
    ball = hypergeo.PoincareBall(c=0.5)
    p = ManifoldParameter(torch.tensor([[0.1, 0.2]]), ball)
    for q in (copy.deepcopy(p), pickle.loads(pickle.dumps(p))):
        assert isinstance(q, ManifoldParameter) and isinstance(q, torch.nn.Parameter)
        assert isinstance(q.manifold, hypergeo.PoincareBall)
        assert float(q.manifold.c) == pytest.approx(0.5)
        assert torch.equal(q.detach(), p.detach()) and q.requires_grad
    buf = io.BytesIO()
    torch.save(p, buf)
    buf.seek(0)
    q = torch.load(buf, weights_only=False)
    assert isinstance(q, ManifoldParameter) and float(q.manifold.c) == pytest.approx(0.5)
    module = torch.nn.Module()
    module.manifold = ball
    module.b = p
    clone = copy.deepcopy(module)
    assert clone.b.manifold is clone.manifold  # one shared copy, not two
    module2 = torch.nn.Module()
    module2.b = ManifoldParameter(torch.zeros(1, 2), ball)
    module2.load_state_dict(module.state_dict())
    assert isinstance(module2.b, ManifoldParameter) and torch.equal(module2.b.detach(), p.detach())
    module2.double()
    assert isinstance(module2.b, ManifoldParameter) and module2.b.dtype == torch.float64
    assert "ManifoldParameter on PoincareBall(c=0.5" in repr(p)


def test_bad_arguments_raise() -> None:
    ball = hypergeo.PoincareBall(c=1.0)
    with pytest.raises(ValueError, match="data must lie on the Poincaré ball"):
        ManifoldParameter(torch.tensor([[0.8, 0.8]]), ball)
    with pytest.raises(ValueError, match="manifold must be"):
        ManifoldParameter(torch.zeros(2), "ball")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="finite"):
        ManifoldParameter(torch.tensor([float("nan"), 0.0]), ball)
    p = [torch.nn.Parameter(torch.zeros(2))]
    with pytest.raises(ValueError, match="lr"):
        RiemannianAdam(p, lr=-1.0)
    with pytest.raises(ValueError, match="betas"):
        RiemannianAdam(p, betas=(0.9, 1.0))
    with pytest.raises(ValueError, match="update"):
        RiemannianSGD(p, lr=0.1, update="euler")
    with pytest.raises(ValueError, match="nesterov"):
        RiemannianSGD(p, lr=0.1, nesterov=True)
