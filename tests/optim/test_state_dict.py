"""State dicts: those saved by hypergeo 0.1.0's optimisers load and continue the trajectory;
new ones round-trip exactly and load with ``weights_only=True``."""

from __future__ import annotations

import importlib.util
import io
from pathlib import Path

import pytest
import torch

import hypergeo
from hypergeo.optim import ManifoldParameter, RiemannianAdam, RiemannianSGD

DATA = Path(__file__).with_name("data")
_spec = importlib.util.spec_from_file_location("make_legacy_state", DATA / "make_legacy_state.py")
legacy = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(legacy)  # type: ignore[union-attr]


@pytest.mark.parametrize("name", ["adam", "sgd"])
def test_state_dict_of_the_previous_release_loads_and_continues(name: str) -> None:
    record = torch.load(DATA / "legacy_state.pt", weights_only=True)[name]
    saved = record["state"]
    # the old layout: integer step counts, no torch flags in the groups
    if name == "adam":
        assert saved["state"][0]["step"] == 5 and isinstance(saved["state"][0]["step"], int)
    assert "foreach" not in saved["param_groups"][0]
    cls, kw = legacy.CONFIGS[name]
    targets, _, _ = legacy.problem()
    x = ManifoldParameter(record["x"].clone(), hypergeo.PoincareBall(c=legacy.C))
    w = torch.nn.Parameter(record["w"].clone())
    opt = cls([x, w], **kw)
    opt.load_state_dict(saved)
    group = opt.param_groups[0]
    assert group["foreach"] is None and group["maximize"] is False and group["stabilize"] is None
    if name == "adam":
        assert torch.is_tensor(opt.state[x]["step"]) and float(opt.state[x]["step"]) == 5
    legacy.train(opt, x, w, targets, 5)
    # the old implementation's own continuation, to rounding (the fused kernel orders the
    # float64 operations differently)
    torch.testing.assert_close(x.detach(), record["x_after"], rtol=0, atol=1e-12)
    torch.testing.assert_close(w.detach(), record["w_after"], rtol=0, atol=1e-12)
    assert (record["x_after"] - record["x"]).abs().max() > 1e-3  # it did move


@pytest.mark.parametrize("opt_cls", [RiemannianAdam, RiemannianSGD])
def test_new_state_dict_round_trips_exactly_through_weights_only(opt_cls) -> None:
    targets, x0, w0 = legacy.problem()
    kw = dict(lr=0.02, momentum=0.9) if opt_cls is RiemannianSGD else dict(lr=0.02, amsgrad=True)

    def fresh(xd: torch.Tensor, wd: torch.Tensor):
        x = ManifoldParameter(xd.clone(), hypergeo.PoincareBall(c=legacy.C))
        w = torch.nn.Parameter(wd.clone())
        return x, w, opt_cls([x, w], stabilize=3, **kw)

    x, w, opt = fresh(x0, w0)
    legacy.train(opt, x, w, targets, 4)
    buf = io.BytesIO()
    torch.save({"opt": opt.state_dict(), "x": x.detach(), "w": w.detach()}, buf)
    legacy.train(opt, x, w, targets, 4)
    buf.seek(0)
    saved = torch.load(buf, weights_only=True)
    x2, w2, opt2 = fresh(saved["x"], saved["w"])
    opt2.load_state_dict(saved["opt"])
    legacy.train(opt2, x2, w2, targets, 4)
    assert torch.equal(x2.detach(), x.detach()) and torch.equal(w2.detach(), w.detach())
