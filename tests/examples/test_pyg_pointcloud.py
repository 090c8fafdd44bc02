"""``examples/pyg_pointcloud.py`` at small size: a PyG pipeline with DHGC on ragged batches.

The full-size run and its printed accuracies are checked by ``tests/test_docs_outputs.py``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pytest
import torch

pytest.importorskip("torch_geometric")
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "examples"))

import pyg_pointcloud as ex
from torch_geometric.loader import DataLoader

import hypergeo


def test_clouds_have_different_sizes_and_batches_are_ragged() -> None:
    data = ex.clouds(12, 20, 40, seed=0)
    sizes = {d.pos.shape[0] for d in data}
    assert len(sizes) > 3 and min(sizes) >= 20 and max(sizes) <= 40
    batch = next(iter(DataLoader(data, batch_size=12)))
    assert batch.pos.shape == (sum(d.pos.shape[0] for d in data), 3)
    assert torch.equal(torch.bincount(batch.batch), torch.tensor([d.pos.shape[0] for d in data]))


def test_net_on_a_pyg_batch_equals_each_cloud_alone() -> None:
    data = ex.clouds(6, 8, 30, seed=1)
    ball = hypergeo.PoincareBall()
    torch.manual_seed(0)
    net = ex.Net(ball, 8, k=10)  # k above the smallest clouds: they get all their points
    batch = next(iter(DataLoader(data, batch_size=6)))
    together = net(batch)
    alone = torch.cat([net(next(iter(DataLoader([d], batch_size=1)))) for d in data])
    torch.testing.assert_close(together, alone, rtol=1e-5, atol=1e-6)


def test_training_runs_at_small_size() -> None:
    args = argparse.Namespace(width=8, k=6, lr=1e-2, epochs=1, seed=0)
    data = ex.clouds(40, 16, 32, seed=2)
    for manifold in (hypergeo.PoincareBall(), hypergeo.Euclidean()):
        acc = ex.accuracy(manifold, data[:30], data[30:], args)
        assert 0.0 <= acc <= 1.0
