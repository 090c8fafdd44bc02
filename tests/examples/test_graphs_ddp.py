"""The graph example across processes (issue 24): two gloo processes on this machine train a
tiny LP and NC problem with DDP, and their per-epoch loss curve equals the one-process curve
within rounding; the two ranks end with the same parameters and the same model selection.
The same two processes first run the CLI under torchrun's variables (rank 0 alone prints).

Why the curves agree: each rank runs the whole encoder on the whole graph with the same seed
(same dropout masks, same negatives), so the forward passes are the one-process forward;
only the targets are split, each rank's loss is ``world * S_r / N`` and DDP averages the
gradients, so the step's loss and gradient are the one-process ones summed in another order
(the shard sums, then the all-reduce).

Tolerances. Each loss term is a mean of ``n <= 35`` non-negative float32 terms (BCE, CE),
so reordering its sum moves it by at most ``~n u`` relative (``u = 2^-24``): ``2e-6``.
Later epochs add the effect of parameters that differ by such roundings. Measured
(docs/graphs.md): at most ``1.1e-7`` on the loss curve and ``8.7e-7`` on the parameters
(relative in norm, per tensor; Adam divides small gradients by small second moments and
amplifies their rounding). ``RTOL_LOSS = 1e-5`` and ``RTOL_PARAM = 1e-4`` leave margins of
about 90 and 100 over that and stay well under what a wrong loss scaling gives, measured by
hand on these cases: a mean per (unequal) shard moves the loss curve by ``2.1e-4`` to
``1.3e-3`` and the parameters by ``4e-3`` to ``7e-2``; a share without the factor ``world``
moves the reported loss by ``0.5`` and the parameters by ``2.1e-3`` to ``0.12``.

The learnable-curvature cases run in float64 (features and parameters), with ``RTOL_LOSS_64
= 1e-12`` and ``RTOL_PARAM_64 = 1e-9``: measured ``4.1e-16`` on the loss curve and ``7.0e-12``
on the parameters (the curvatures' ``raw_c`` the largest), margins of over 100; in float32
their undecayed curvature gradients sit at their rounding (see :data:`CASES`).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import socket
from dataclasses import replace
from pathlib import Path
from typing import Any

import graph_files as gf
import pytest
import torch
import torch.distributed as dist

import examples.graphs.train as train
from examples.graphs.__main__ import main
from examples.graphs.data import load_dataset
from examples.graphs.train import Config, Problem, fit, prepare

pytestmark = [
    pytest.mark.distributed,
    pytest.mark.skipif(
        not (dist.is_available() and dist.is_gloo_available()),
        reason="torch.distributed with gloo is unavailable",
    ),
]

RTOL_LOSS = 1e-5
RTOL_PARAM = 1e-4
#: The same in float64, for the learnable-curvature cases (see the module docstring).
RTOL_LOSS_64 = 1e-12
RTOL_PARAM_64 = 1e-9
EPOCHS = 6
#: (task, data set, protocol, model, dropout, weight decay, dtype): dropout and learnable
#: curvatures on the ball and the hyperboloid, HGCN's negatives (from its pool) and fresh
#: ones (``negative_sampling``); weight decay so that a missing factor ``world`` in the loss
#: share would show in the parameters (Adam alone is blind to a constant gradient scale).
#: The learnable-curvature cases run in float64: the example does not decay a curvature, and
#: on these tiny problems its gradient is a sum of cancelling terms near its float32
#: rounding, which Adam normalises, so in float32 the two summation orders give curvatures
#: 1.5e-3 to 6.4e-3 apart (a genuine float32 effect, not a scaling error).
CASES = [
    ("lp", "disease_lp", "hgcn", "hgcn-ball-learnable-c", 0.2, 1e-3, torch.float64),
    ("lp", "disease_lp", "fixed", "dhgc-hyperboloid", 0.0, 0.0, torch.float32),
    ("nc", "disease_nc", "hgcn", "hgcn-hyperboloid-learnable-c", 0.2, 1e-3, torch.float64),
    ("nc", "cora", "fixed", "gcn", 0.5, 5e-4, torch.float32),
]


def _problem(data_dir: Path, case: tuple[Any, ...]) -> tuple[Any, Config, Problem]:
    """The case's data, config and problem; NC drops one training node so that the two
    shards are unequal (35 LP positives are already odd), where a mean per shard is wrong."""
    task, name, protocol, model, dropout, wd, dtype = case
    data = load_dataset(name, data_dir, use_feats=name != "disease_nc")
    data = replace(data, x=data.x.to(dtype))
    cfg = Config(task, protocol, model, seed=3, epochs=EPOCHS, dropout=dropout, weight_decay=wd)
    prob = prepare(data, cfg)
    if prob.node is not None:
        prob = replace(prob, node=prob.node._replace(train=prob.node.train[:-1]))
    count = prob.link.train_pos.shape[1] if prob.link is not None else prob.node.train.numel()
    assert count % 2 == 1
    return data, cfg, prob


def _run(data_dir: Path, case: tuple[Any, ...], rank: int, world: int) -> dict[str, Any]:
    """``fit`` of the case on this rank: the loss curve, the final parameters, the choice."""
    data, cfg, prob = _problem(data_dir, case)
    built: list[torch.nn.Module] = []
    build = train.build_model

    def spy(name: str, spec: Any) -> torch.nn.Module:
        built.append(build(name, spec))
        return built[-1]

    train.build_model = spy  # type: ignore[assignment]
    default = torch.get_default_dtype()
    torch.set_default_dtype(case[-1])  # the model's parameters in the case's dtype
    try:
        r = fit(data, replace(cfg, rank=rank, world=world), prob)
    finally:
        train.build_model = build  # type: ignore[assignment]
        torch.set_default_dtype(default)
    params = {k: v.detach().clone() for k, v in built[0].state_dict().items()}
    return {"losses": r.losses, "params": params, "best": r.best_epoch, "val": r.val}


def _cli(data_dir: Path, out: Path) -> list[str]:
    """The command line of ``python -m examples.graphs`` that each rank runs."""
    args = ["lp", "--data-dir", str(data_dir), "--dataset", "disease_lp", "--model", "mlp"]
    return [*args, "--seeds", "1", "--epochs", "3", "--json", str(out / "rows.json")]


def _worker(rank: int, world: int, port: int, data_dir: str, out: str) -> None:
    """One rank: the CLI under torchrun's environment (``env://``), then :data:`CASES`."""
    torch.set_num_threads(1)
    env = {"RANK": rank, "WORLD_SIZE": world, "LOCAL_RANK": rank, "MASTER_PORT": port}
    os.environ.update({k: str(v) for k, v in env.items()}, MASTER_ADDR="127.0.0.1")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        code = main(_cli(Path(data_dir), Path(out)))
    assert not dist.is_initialized()  # main destroyed its group
    store = os.path.join(out, "store")
    dist.init_process_group("gloo", init_method=f"file://{store}", rank=rank, world_size=world)
    try:
        runs = [_run(Path(data_dir), case, rank, world) for case in CASES]
    finally:
        dist.destroy_process_group()
    torch.save(
        {"cli": (code, printed.getvalue()), "runs": runs},
        os.path.join(out, f"rank{rank}.pt"),
    )


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Each case trained by one process (here) and by two spawned gloo processes, which
    first run the CLI as ``torchrun --nproc-per-node 2`` would."""
    import torch.multiprocessing as mp

    data_dir = gf.write_all(tmp_path_factory.mktemp("hgcn_data"))
    out = tmp_path_factory.mktemp("ddp")
    mp.spawn(_worker, (2, _free_port(), str(data_dir), str(out)), nprocs=2, join=True)
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        one = [_run(data_dir, case, 0, 1) for case in CASES]
    finally:
        torch.set_num_threads(before)
    two = [torch.load(out / f"rank{r}.pt", weights_only=True) for r in range(2)]
    rows = json.loads((out / "rows.json").read_text())
    cli = [t["cli"] for t in two]
    return {"one": one, "rank0": two[0]["runs"], "rank1": two[1]["runs"], "rows": rows, "cli": cli}


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    """``|a - b| / |b|`` in float64 (the 2-norm over the tensor)."""
    a, b = a.double(), b.double()
    return float((a - b).norm() / b.norm().clamp_min(1e-30))


@pytest.mark.parametrize("i", range(len(CASES)), ids=[f"{c[0]}-{c[2]}-{c[3]}" for c in CASES])
def test_two_process_curve_equals_one_process(
    runs: dict[str, list[dict[str, Any]]], i: int
) -> None:
    one, r0, r1 = runs["one"][i], runs["rank0"][i], runs["rank1"][i]
    wide = CASES[i][-1] == torch.float64
    rtol_loss, rtol_param = (RTOL_LOSS_64, RTOL_PARAM_64) if wide else (RTOL_LOSS, RTOL_PARAM)
    curve = torch.tensor(one["losses"], dtype=torch.float64)
    assert curve.numel() == EPOCHS and bool(torch.isfinite(curve).all())
    assert bool((curve[1:] != curve[0]).any())  # it trains: the curve moves
    # the global loss is reduced across ranks: both ranks hold the same curve
    assert r0["losses"] == r1["losses"]
    two = torch.tensor(r0["losses"], dtype=torch.float64)
    assert float(((two - curve).abs() / curve.abs()).max()) < rtol_loss
    # all-reduced gradients, one optimiser step each: the same parameters on both ranks
    # (bit for bit: a sum of two gradients is the same sum on both ranks, addition commutes)
    # and, up to rounding, the one-process ones
    assert r0["params"].keys() == one["params"].keys()
    for k, p in one["params"].items():
        assert torch.equal(r0["params"][k], r1["params"][k]), k
        assert r0["params"][k].dtype == p.dtype
        assert _rel(r0["params"][k], p) < rtol_param, k
    # model selection agrees on the ranks (rank 0's validation score decides)
    assert r0["best"] == r1["best"] and r0["val"] == r1["val"]


def test_cli_under_torchrun_env(runs: dict[str, Any]) -> None:
    """``python -m examples.graphs`` under torchrun's variables (what ``torchrun
    --nproc-per-node 2 -m examples.graphs lp ...`` sets): it trains with ``world = 2``, only
    rank 0 prints and writes ``--json``."""
    (code0, text0), (code1, text1) = runs["cli"]
    assert code0 == code1 == 0
    assert text0.count("lp disease_lp hgcn mlp: ") == 1 and text1 == ""
    (row,) = runs["rows"]  # one row: rank 1 wrote nothing
    assert row["config"]["world"] == 2 and len(row["runs"][0]["losses"]) == 3


def test_launch_from_env(monkeypatch: pytest.MonkeyPatch) -> None:
    """torchrun's variables, defaults without them, a bad value named."""
    from examples.graphs.distributed import Launch, backend_for, launch_from_env, wrap

    for k in ("RANK", "WORLD_SIZE", "LOCAL_RANK"):
        monkeypatch.delenv(k, raising=False)
    assert launch_from_env() == Launch(0, 1, 0)
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "1")
    monkeypatch.setenv("LOCAL_RANK", "1")
    assert launch_from_env() == Launch(1, 2, 1)
    monkeypatch.setenv("RANK", "2")
    with pytest.raises(ValueError, match="RANK must be in"):
        launch_from_env()
    monkeypatch.setenv("WORLD_SIZE", "two")
    with pytest.raises(ValueError, match="WORLD_SIZE must be an integer"):
        launch_from_env()
    assert (backend_for("cpu"), backend_for("cuda:0")) == ("gloo", "nccl")
    m = torch.nn.Linear(2, 2)
    assert wrap(m, 1) is m
    with pytest.raises(ValueError, match="no process group"):
        wrap(m, 2)
    with pytest.raises(ValueError, match="rank must be in"):
        Config(rank=2, world=2)
    with pytest.raises(ValueError, match="world must be >= 1"):
        Config(world=0)
