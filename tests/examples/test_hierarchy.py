"""examples/hierarchy: data generators, reconstruction metrics, pictures, both commands end to
end at tiny size, and the quickstart."""

from __future__ import annotations

import itertools
import math
import runpy
import sys
from pathlib import Path

import pytest
import torch

import hypergeo
from examples.hierarchy import classify, embed
from examples.hierarchy.__main__ import build_parser
from examples.hierarchy.data import (
    balanced_tree,
    disease_tree,
    grid_graph,
    icd10_tree,
    random_tree,
    tree_from_parents,
)
from examples.hierarchy.draw import geodesic_arcs
from examples.hierarchy.metrics import reconstruction
from hypergeo.graph import gromov_delta, shortest_path_lengths

pytestmark = pytest.mark.usefixtures("one_thread")
ROOT = Path(__file__).resolve().parents[2]


def ancestors(parent: list[int], v: int) -> set[int]:
    out = set()
    while parent[v] >= 0:
        v = parent[v]
        out.add(v)
    return out


def test_trees_depths_closure_and_relations() -> None:
    t = balanced_tree(3, 3)
    assert t.num_nodes == 40 and t.depth.tolist().count(3) == 27
    rt = random_tree(30, seed=2)
    for tree in (t, rt):
        par = tree.parent.tolist()
        closure = {tuple(p) for p in tree.closure().T.tolist()}
        assert closure == {(a, v) for v in range(tree.num_nodes) for a in ancestors(par, v)}
        assert len(closure) == int(tree.depth.sum())
        u, v = torch.meshgrid(
            torch.arange(tree.num_nodes), torch.arange(tree.num_nodes), indexing="ij"
        )
        rel = tree.related(u, v)
        ref = torch.tensor(
            [
                [
                    a == b or a in ancestors(par, b) or b in ancestors(par, a)
                    for b in range(tree.num_nodes)
                ]
                for a in range(tree.num_nodes)
            ]
        )
        assert torch.equal(rel, ref)
        assert gromov_delta(edge_index=tree.edge_index).delta == 0.0
    with pytest.raises(ValueError, match="parent"):
        tree_from_parents([0, 0], "bad")


def test_icd10_tree_from_the_registry_package() -> None:
    pytest.importorskip("simple_icd_10")
    t = icd10_tree(1)
    assert t.num_nodes == 23 and t.depth.tolist().count(1) == 22
    t3 = icd10_tree(3)
    assert t3.num_nodes == 1854 and int(t3.depth.max()) == 3


def test_node_data_generators() -> None:
    d = disease_tree(depth=3, seed=1)
    n = d.labels.numel()
    assert d.edge_index.shape == (2, 2 * (n - 1)) and d.features.shape == (n, 16)
    assert torch.equal(d.train | d.val | d.test, torch.ones(n, dtype=torch.bool))
    assert int(d.train.sum()) == int(0.3 * n) and not (d.train & d.test).any()
    assert d.features.norm(dim=-1).mean() == pytest.approx(1.0)
    g = grid_graph(side=6, flip=0.0, seed=0)
    assert g.edge_index.shape == (2, 2 * 2 * 6 * 5) and g.labels.numel() == 36
    assert len(set(g.labels.tolist())) == 4  # every seed node keeps its class without flips
    assert gromov_delta(edge_index=g.edge_index).delta == 5.0  # the 6 x 6 grid: side - 1
    again = disease_tree(depth=3, seed=1)
    assert torch.equal(again.features, d.features) and torch.equal(again.labels, d.labels)


def brute_metrics(z: torch.Tensor, tree, manifold) -> tuple[float, float]:
    """Nickel & Kiela's MAP and mean rank by loops over nodes (independent of the vectorised
    code: per node, sort all others by distance and walk the list)."""
    N = tree.num_nodes
    par = tree.parent.tolist()
    aps, ranks = [], []
    D = manifold.cdist(z, z)
    for u in range(N):
        rel = {v for v in range(N) if v != u and (v in ancestors(par, u) or u in ancestors(par, v))}
        if not rel:
            continue
        others = sorted((float(D[u, v]), v) for v in range(N) if v != u)
        hits, ap = 0, 0.0
        for pos, (_, v) in enumerate(others, start=1):
            if v in rel:
                hits += 1
                ap += hits / pos
                ranks.append(1 + sum(1 for d, w in others if w not in rel and d < D[u, v]))
        aps.append(ap / len(rel))
    return sum(aps) / len(aps), sum(ranks) / len(ranks)


@pytest.mark.parametrize("manifold", [hypergeo.PoincareBall(c=1.0), hypergeo.Euclidean()])
def test_reconstruction_metrics_against_loops(manifold: hypergeo.Manifold) -> None:
    tree = random_tree(25, seed=4)
    z = manifold.expmap0(0.5 * torch.randn(25, 2, generator=torch.Generator().manual_seed(0)))
    tdist = shortest_path_lengths(tree.edge_index, 25)
    got = reconstruction(z, tree, manifold, tdist, chunk=7)
    mean_ap, mean_rank = brute_metrics(z, tree, manifold)
    assert got.mean_ap == pytest.approx(mean_ap, rel=1e-6)
    assert got.mean_rank == pytest.approx(mean_rank, rel=1e-9)


def test_distortion_is_zero_for_a_scaled_isometry_and_known_otherwise() -> None:
    path = tree_from_parents([-1, 0, 1, 2, 3, 4], "path")
    z = 3.0 * torch.arange(6, dtype=torch.float64)[:, None]  # a path placed at spacing 3
    tdist = shortest_path_lengths(path.edge_index, 6)
    r = reconstruction(z, path, hypergeo.Euclidean(), tdist)
    assert r.distortion == pytest.approx(0.0, abs=1e-12) and r.mean_ap == 1.0 and r.mean_rank == 1.0
    star = tree_from_parents([-1, 0, 0, 0], "star")  # leaves on a unit circle, root at 0
    ang = torch.tensor([0.0, 2.1, 4.2], dtype=torch.float64)
    z = torch.cat([torch.zeros(1, 2, dtype=torch.float64), torch.stack([ang.cos(), ang.sin()], 1)])
    r = reconstruction(z, star, hypergeo.Euclidean(), shortest_path_lengths(star.edge_index, 4))
    # ratios: 1 (x3, root-leaf) and sqrt(3)/2 nearly (x3, leaf-leaf at tree distance 2):
    leaf = float((z[1] - z[2]).norm()) / 2
    ratios = sorted(
        [1.0] * 3 + [leaf, float((z[2] - z[3]).norm()) / 2, float((z[1] - z[3]).norm()) / 2]
    )
    best = min(sum(abs(s * q - 1) for q in ratios) / 6 for s in [1 / q for q in ratios])
    assert r.distortion == pytest.approx(best, rel=1e-9)


def test_geodesic_arcs_end_at_the_points_and_are_geodesics() -> None:
    g = torch.Generator().manual_seed(0)
    x = hypergeo.poincare.expmap0(torch.randn(5, 2, generator=g, dtype=torch.float64), c=0.5)
    y = hypergeo.poincare.expmap0(torch.randn(5, 2, generator=g, dtype=torch.float64), c=0.5)
    arcs = geodesic_arcs(x, y, 0.5, steps=9)
    torch.testing.assert_close(arcs[:, 0], x)
    torch.testing.assert_close(arcs[:, -1], y)
    d = hypergeo.poincare.dist
    total = d(x[:, None], arcs, c=0.5) + d(arcs, y[:, None], c=0.5)
    torch.testing.assert_close(total, d(x, y, c=0.5)[:, None].expand_as(total))


def test_embed_command_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("PIL")
    from PIL import Image

    trees = "balanced,random,icd10" if _has_icd() else "balanced,random"
    args = build_parser().parse_args(
        [
            "embed",
            "--trees",
            trees,
            "--branching",
            "2",
            "--depth",
            "3",
            "--random-nodes",
            "12",
            "--icd-depth",
            "1",
            "--epochs",
            "2",
            "--seeds",
            "0,1",
            "--out",
            str(tmp_path),
            "--no-progress",
        ]
    )
    results = embed.run(args)
    out = capsys.readouterr().out
    assert out.count("| ball-2 |") == len(trees.split(","))
    for per_space in results.values():
        assert set(per_space) == set(embed.SPACES)
        for runs in per_space.values():
            assert len(runs) == 2 and all(0 < r.mean_ap <= 1 and r.mean_rank >= 1 for r in runs)
    pngs = sorted(tmp_path.glob("*.png"))
    assert len(pngs) == len(trees.split(","))
    with Image.open(pngs[0]) as im:
        im.verify()
    with Image.open(pngs[0]) as im:
        assert im.size == (2 * 520, 520)  # ball-2 beside euclid-2
    assert (tmp_path / "table.md").read_text().startswith("| tree |")


def _has_icd() -> bool:
    try:
        import simple_icd_10  # noqa: F401
    except ImportError:
        return False
    return True


def test_classify_command_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = build_parser().parse_args(
        [
            "classify",
            "--dims",
            "2,4",
            "--seeds",
            "0,1",
            "--tree-depth",
            "3",
            "--grid-side",
            "5",
            "--epochs",
            "3",
            "--out",
            str(tmp_path),
            "--no-progress",
        ]
    )
    acc = classify.run(args)
    out = capsys.readouterr().out
    assert len(acc) == 2 * 2 * 2 and all(
        len(v) == 2 and all(0 <= a <= 1 for a in v) for v in acc.values()
    )
    assert "| disease-like tree |" in out and "| grid 5x5 | 25 | 4 (1.00, exact) | 2 |" in out
    assert " ± " in out and (tmp_path / "table.md").exists()


def test_hyperbolic_gcn_on_both_manifolds_is_finite_with_gradients() -> None:
    data = disease_tree(depth=3, seed=0)
    for m in (hypergeo.PoincareBall(c=0.7), hypergeo.Euclidean()):
        model = classify.HyperbolicGCN(16, 3, data.num_classes, m)
        logits = model(data.features, data.edge_index)
        assert logits.shape == (data.labels.numel(), data.num_classes)
        logits.sum().backward()
        assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in model.parameters())


def test_quickstart_runs_at_tiny_size(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """In-process, as ``python examples/quickstart.py --depth 3 --epochs 3`` runs it (the
    script's folder first on sys.path); the full size is re-run by test_docs_outputs."""
    monkeypatch.syspath_prepend(str(ROOT / "examples"))
    monkeypatch.setattr(sys, "argv", ["quickstart.py", "--depth", "3", "--epochs", "3"])
    before = torch.get_num_threads()
    runpy.run_path(str(ROOT / "examples" / "quickstart.py"), run_name="__main__")
    torch.set_num_threads(before)
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 3 and lines[0].startswith("disease-like tree (N=")
    assert lines[1].startswith("PoincareBall(c=1, learnable=False), d=2: test accuracy 0.")
    assert lines[2].startswith("Euclidean(), d=2: test accuracy 0.")
    assert math.isfinite(float(lines[2].rsplit(" ", 1)[1]))


def test_unknown_names_are_errors() -> None:
    with pytest.raises(ValueError, match="--trees"):
        embed.run(build_parser().parse_args(["embed", "--trees", "oak", "--no-progress"]))
    with pytest.raises(ValueError, match="--spaces"):
        embed.run(build_parser().parse_args(["embed", "--spaces", "sphere-2", "--no-progress"]))
    assert list(itertools.islice(embed.SPACES, 1)) == ["ball-2"]
