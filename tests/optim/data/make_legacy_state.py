"""Write ``legacy_state.pt``: optimiser state dicts saved by hypergeo 0.1.0's optimisers.

Run once against the implementation before the fused rewrite (commit 16d5aba), e.g.::

    git archive 16d5aba hypergeo | tar -x -C /tmp/legacy
    PYTHONPATH=/tmp/legacy python tests/optim/data/make_legacy_state.py

For each optimiser it trains a ball parameter and a plain one for 5 steps, stores the state
dict and the parameters, trains 5 more steps and stores the result, so that
``tests/optim/test_state_dict.py`` can check that today's optimisers load the old state
(integer step counts, no torch flags in the groups) and continue on the same trajectory.
"""

from __future__ import annotations

import copy
import sys
from pathlib import Path

import torch

import hypergeo
from hypergeo import poincare
from hypergeo.optim import ManifoldParameter, RiemannianAdam, RiemannianSGD

C = 0.7


def problem() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(3)
    targets = poincare.expmap0(0.6 * torch.randn(5, 3, 4, generator=g, dtype=torch.float64), c=C)
    x0 = poincare.expmap0(torch.randn(3, 4, generator=g, dtype=torch.float64), c=C)
    w0 = torch.randn(4, generator=g, dtype=torch.float64)
    return targets, x0, w0


def loss(x: torch.Tensor, w: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    d = poincare.dist(x.unsqueeze(0), targets, c=C)
    return (d**2).sum() + ((w - x.detach().sum(0)) ** 2).sum() + (w**4).sum()


CONFIGS = {
    "adam": (RiemannianAdam, dict(lr=0.02, amsgrad=True, weight_decay=0.01)),
    "sgd": (RiemannianSGD, dict(lr=0.01, momentum=0.9, nesterov=True)),
}


def train(opt: torch.optim.Optimizer, x, w, targets, steps: int) -> None:
    for _ in range(steps):
        opt.zero_grad()
        loss(x, w, targets).backward()
        opt.step()


def main(out: Path) -> None:
    record = {}
    for name, (cls, kw) in CONFIGS.items():
        targets, x0, w0 = problem()
        x = ManifoldParameter(x0.clone(), hypergeo.PoincareBall(c=C))
        w = torch.nn.Parameter(w0.clone())
        opt = cls([x, w], **kw)
        train(opt, x, w, targets, 5)
        record[name] = {
            "state": copy.deepcopy(opt.state_dict()),
            "x": x.detach().clone(),
            "w": w.detach().clone(),
        }
        train(opt, x, w, targets, 5)
        record[name]["x_after"] = x.detach().clone()
        record[name]["w_after"] = w.detach().clone()
    torch.save(record, out)


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).with_name("legacy_state.pt"))
