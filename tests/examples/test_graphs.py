"""The graph example: loaders on tiny files in HGCN's real formats (malicious pickles
refused, nothing run), both protocols' splits, the metrics, and one tiny training run per
protocol and task."""

from __future__ import annotations

import itertools
import json
import pickle
from pathlib import Path
from typing import Any

import graph_files as gf
import numpy as np
import pytest
import torch

import hypergeo
from examples.dhanet.files import DataFileError
from examples.graphs.__main__ import TUNE_GRID, main
from examples.graphs.data import MissingDataError, load_dataset, missing_files
from examples.graphs.metrics import accuracy, average_precision, f1, roc_auc
from examples.graphs.models import MODELS, ModelSpec, build_model
from examples.graphs.protocols import (
    fixed_link_task,
    hgcn_link_task,
    hgcn_node_split,
    split_overlap,
    stratified_split,
)
from examples.graphs.train import Config, fit, prepare

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return gf.write_all(tmp_path_factory.mktemp("hgcn_data"))


# ---- loaders ------------------------------------------------------------------------------


def test_loaders_read_the_real_formats(data_dir: Path) -> None:
    lp = load_dataset("disease_lp", data_dir)
    assert (lp.num_nodes, lp.num_edges, tuple(lp.x.shape)) == (40, 39, (40, 5))
    assert lp.x.dtype == torch.float32 and lp.y is not None
    nc = load_dataset("disease_nc", data_dir, use_feats=False)
    assert nc.identity_features and torch.equal(nc.x, torch.eye(40))
    air = load_dataset("airport", data_dir)
    # 60 tree edges + (10, 12) + the self loop (15, 15), node ids 10.. mapped in order
    assert (air.num_nodes, air.num_edges) == (60, 60) and air.loops.tolist() == [5]
    assert air.y is not None and torch.bincount(air.y).tolist() == [15, 15, 15, 15]
    cora = load_dataset("cora", data_dir)
    assert cora.split is not None and cora.num_nodes == 54 and cora.x.shape == (54, 8)
    assert cora.split["test"].tolist() == list(range(44, 54))
    assert cora.split["val"].tolist() == list(range(14, 44))
    for g in (lp, nc, air, cora):
        e = g.edge_index
        assert bool((e[0] != e[1]).all())  # no self loops, both directions, once each
        pairs = set(map(tuple, e.t().tolist()))
        assert len(pairs) == e.shape[1] and all((v, u) in pairs for u, v in pairs)


def test_planetoid_test_nodes_are_reordered(data_dir: Path) -> None:
    """Planetoid stores test rows in the shuffled order of test.index; the loader puts row
    ``i`` of tx / ty at node ``test.index[i]`` (Kipf's and HGCN's reordering)."""
    cora = load_dataset("cora", data_dir)
    order = [int(s) for s in (data_dir / "cora/ind.cora.test.index").read_text().split()]
    labels = np.arange(54) % 3  # what graph_files wrote per node id
    assert cora.y is not None and cora.y.tolist() == labels.tolist()
    assert sorted(order) == list(range(44, 54))


def test_disease_features_match_the_npz(data_dir: Path) -> None:
    z = np.load(data_dir / "disease_lp/disease_lp.feats.npz")
    dense = np.zeros(tuple(z["shape"]))
    for r in range(dense.shape[0]):
        lo, hi = z["indptr"][r], z["indptr"][r + 1]
        dense[r, z["indices"][lo:hi]] = z["data"][lo:hi]
    assert np.array_equal(load_dataset("disease_lp", data_dir).x.numpy(), dense)


def test_missing_files_are_all_named(tmp_path: Path, data_dir: Path) -> None:
    with pytest.raises(MissingDataError) as err:
        load_dataset("disease_nc", data_dir)  # no feats.npz, as HGCN's mirror
    assert "disease_nc.feats.npz" in str(err.value) and "--no-feats" in str(err.value)
    assert isinstance(err.value, FileNotFoundError)
    with pytest.raises(MissingDataError) as err:
        load_dataset("pubmed", tmp_path)
    assert len(err.value.missing) == 8 and "ind.pubmed.allx" in str(err.value)
    assert missing_files("cora", data_dir) == []
    with pytest.raises(ValueError, match="dataset must be one of"):
        load_dataset("citeseer", data_dir)


def _copy(data_dir: Path, tmp_path: Path) -> Path:
    import shutil

    shutil.copytree(data_dir, tmp_path / "d")
    return tmp_path / "d"


@pytest.mark.parametrize(
    ("dataset", "part", "protocol"),
    [("airport", "airport.p", 3)]
    + [("cora", f"ind.cora.{p}", 2) for p in ("x", "y", "allx", "ally", "tx", "ty", "graph")],
)
def test_malicious_pickles_are_refused_unrun(
    dataset: str, part: str, protocol: int, data_dir: Path, tmp_path: Path
) -> None:
    """``os.system`` in place of the file, and inside the file's real content: refused,
    nothing ran, the error names the file and the global."""
    root = _copy(data_dir, tmp_path)
    path = root / dataset / part
    marker = tmp_path / "ran"
    pickle.loads(pickle.dumps(gf.Payload(marker)))  # the payload works under plain pickle
    assert marker.exists()
    marker.unlink()
    payloads = [gf.Payload(marker)]
    if dataset == "airport":
        gf.write_airport(root, payload=gf.Payload(marker))
        payloads = []
        with pytest.raises(DataFileError) as err:
            load_dataset(dataset, root)
        assert str(path) in str(err.value) and "system" in str(err.value)
        assert "nothing from the file was run" in str(err.value) and not marker.exists()
    for payload in payloads:
        path.write_bytes(gf.dumps(payload, protocol=protocol))
        with pytest.raises(DataFileError) as err:
            load_dataset(dataset, root)
        assert str(path) in str(err.value) and "refused global" in str(err.value)
        assert "system" in str(err.value) and not marker.exists()


@pytest.mark.parametrize(
    ("dataset", "part", "content", "match"),
    [
        ("airport", "airport.p", b"", "empty file"),
        ("airport", "airport.p", b"\x80\x03cnetworkx.classes.graph\nGra", "not a complete pickle"),
        ("airport", "airport.p", "pickle:networkx.classes.digraph.DiGraph", "refused global"),
        ("cora", "ind.cora.graph", "pickle:collections.OrderedDict", "refused global"),
        ("cora", "ind.cora.test.index", b"1\nx\n", "not a list of integers"),
        ("cora", "ind.cora.test.index", b"1\n2\n", "test indices"),
        ("disease_lp", "disease_lp.edges.csv", b"0,1\n2\n", "line 2 is not 'a,b'"),
        ("disease_lp", "disease_lp.labels.npy", b"junk", "not a readable .npy"),
        ("disease_lp", "disease_lp.feats.npz", b"PK junk", "not a readable npz"),
    ],
)
def test_corrupt_files_are_named(
    dataset: str, part: str, content: bytes | str, match: str, data_dir: Path, tmp_path: Path
) -> None:
    root = _copy(data_dir, tmp_path)
    path = root / dataset / part
    if isinstance(content, str):  # a pickle of another class of the same family
        module, name = content.removeprefix("pickle:").rsplit(".", 1)
        content = gf.dumps(gf.foreign(module, name, {}), protocol=3)
    path.write_bytes(content)
    with pytest.raises(DataFileError, match=match) as err:
        load_dataset(dataset, root)
    assert str(path) in str(err.value)


def test_inconsistent_sparse_matrix_is_refused(data_dir: Path, tmp_path: Path) -> None:
    root = _copy(data_dir, tmp_path)
    bad = gf.csr(np.eye(4))
    bad._state["indices"] = np.array([0, 1, 2, 9], dtype=np.int32)  # column 9 of 4
    (root / "cora/ind.cora.allx").write_bytes(gf.dumps(bad))
    with pytest.raises(DataFileError, match="inconsistent csr matrix") as err:
        load_dataset("cora", root)
    assert "ind.cora.allx" in str(err.value)


def test_loading_needs_no_networkx_or_scipy(data_dir: Path) -> None:
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['networkx'] = None; sys.modules['scipy'] = None\n"
        "from examples.graphs.data import load_dataset\n"
        f"for n in ('airport', 'cora', 'disease_lp'): load_dataset(n, {str(data_dir)!r})\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).parents[2])


# ---- protocols ----------------------------------------------------------------------------


def test_hgcn_link_split_semantics(data_dir: Path) -> None:
    """HGCN's mask_edges: its fractions, the complement's upper triangle with the diagonal as
    negatives, and held-out edges inside the training negatives (HGCN's protocol)."""
    g = load_dataset("airport", data_dir)
    t = hgcn_link_task(g, 0.1, 0.2, seed=7)
    m = g.num_edges + 1  # the self loop counts as an edge in HGCN's triu
    assert t.val_pos.shape[1] == int(0.1 * m) and t.test_pos.shape[1] == int(0.2 * m)
    assert t.train_pos.shape[1] == m - int(0.1 * m) - int(0.2 * m)
    pool = set(map(tuple, t.train_neg_pool.t().tolist()))
    held_out = set(map(tuple, torch.cat([t.val_pos, t.test_pos], 1).t().tolist()))
    assert held_out <= pool  # HGCN trains on its val / test edges as negatives
    assert any(u == v for u, v in pool)  # and on self loops
    assert t.normalize_flat and torch.equal(t.edge_index, t.test_edge_index)
    again = hgcn_link_task(g, 0.1, 0.2, seed=7)
    assert all(torch.equal(a, b) for a, b in zip(t[:-2], again[:-2], strict=True))


def test_fixed_link_split_has_no_leak(data_dir: Path) -> None:
    g = load_dataset("disease_lp", data_dir)
    t = fixed_link_task(g, 0.1, 0.2, seed=3)
    assert t.train_neg_pool is None and not t.normalize_flat
    graph = set(map(tuple, t.edge_index.t().tolist()))
    for part in (t.val_pos, t.test_pos, t.val_neg, t.test_neg):
        assert not set(map(tuple, part.t().tolist())) & graph
    test_graph = set(map(tuple, t.test_edge_index.t().tolist()))
    assert set(map(tuple, t.val_pos.t().tolist())) <= test_graph  # PyG: val edges at test


def test_hgcn_node_split_leaks_on_four_classes() -> None:
    """HGCN's split_data takes label != 0 as "positive" and label != 1 as "negative": on
    four classes, classes 2 and 3 are in both, so test nodes are also training nodes."""
    y = torch.arange(400) % 4
    v, te, tr = hgcn_node_split(y, 0.15, 0.15, seed=0)
    o = split_overlap(tr, v, te)
    assert o["test&train"] > 0.3 * o["test"]
    yb = torch.arange(400) % 2  # two classes: disjoint, as HGCN intended
    v, te, tr = hgcn_node_split(yb, 0.15, 0.15, seed=0)
    o = split_overlap(tr, v, te)
    assert o["test&train"] == o["val&train"] == o["test&val"] == 0
    assert o["train"] + o["val"] + o["test"] == 400


def test_stratified_split() -> None:
    y = torch.tensor([0] * 50 + [1] * 30 + [2] * 20)
    tr, v, te = stratified_split(y, 0.1, 0.6, seed=1)
    assert not (set(tr.tolist()) & set(v.tolist()) or set(tr.tolist()) & set(te.tolist()))
    assert len(tr) + len(v) + len(te) == 100
    for c, n in ((0, 50), (1, 30), (2, 20)):
        assert int((y[te] == c).sum()) == round(0.6 * n) and int((y[v] == c).sum()) == round(
            0.1 * n
        )


# ---- metrics ------------------------------------------------------------------------------


def test_metrics_against_their_definitions() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        n = int(rng.integers(4, 40))
        y = rng.integers(0, 2, n)
        y[:2] = [0, 1]
        s = np.round(rng.normal(size=n), 1)  # ties
        pos, neg = s[y == 1], s[y == 0]
        pairs = [(p > q) + 0.5 * (p == q) for p, q in itertools.product(pos, neg)]
        assert roc_auc(y, s) == pytest.approx(np.mean(pairs), abs=1e-12)
        thresholds = np.unique(s)[::-1]
        prec = [y[s >= th].mean() for th in thresholds]
        rec = [y[s >= th].sum() / y.sum() for th in thresholds]
        ap = sum((r1 - r0) * p for r0, r1, p in zip([0, *rec[:-1]], rec, prec, strict=True))
        assert average_precision(y, s) == pytest.approx(ap, abs=1e-12)
        a, b = rng.integers(0, 3, n), rng.integers(0, 3, n)
        assert f1(a, b, "micro", 3) == pytest.approx(accuracy(a, b))
        per = []
        for c in range(3):
            tp, fp, fn = (
                ((a == c) & (b == c)).sum(),
                ((a != c) & (b == c)).sum(),
                ((a == c) & (b != c)).sum(),
            )
            per.append(0 if tp + fp + fn == 0 else 2 * tp / (2 * tp + fp + fn))
        assert f1(a, b, "macro", 3) == pytest.approx(np.mean(per))
    with pytest.raises(ValueError, match="both classes"):
        roc_auc(np.ones(3), np.ones(3))


def test_metrics_against_sklearn() -> None:
    sk = pytest.importorskip("sklearn.metrics")
    rng = np.random.default_rng(1)
    y, s = rng.integers(0, 2, 200), rng.normal(size=200)
    assert roc_auc(y, s) == pytest.approx(sk.roc_auc_score(y, s))
    assert average_precision(y, s) == pytest.approx(sk.average_precision_score(y, s))


# ---- models and training ------------------------------------------------------------------


def test_unknown_models_are_named() -> None:
    with pytest.raises(ValueError, match="model must be one of"):
        build_model("gin", ModelSpec(in_dim=3))


TODAY = [
    "hgcn-ball",
    "hgcn-hyperboloid-att",
    "hgcn-ball-mid-learnable-c",
    "hgcn-flat",
    "hybonet",
    "dhgc-ball",
    "dhgc-hyperboloid",
    "dhgc-flat",
    "mlp",
    "gcn",
    "gat",
]


@pytest.mark.parametrize("protocol", ["hgcn", "fixed"])
@pytest.mark.parametrize(("task", "dataset"), [("lp", "disease_lp"), ("nc", "airport")])
def test_tiny_training_run(protocol: str, task: str, dataset: str, data_dir: Path) -> None:
    """Every model of today trains a few epochs under both protocols: finite, in-range
    metrics; the same seed gives the same numbers."""
    g = load_dataset(dataset, data_dir)
    base = Config(task=task, protocol=protocol, epochs=6, patience=3, min_epochs=2, dropout=0.1)
    prob = prepare(g, base)
    for model in TODAY:
        cfg = Config(**{**base.__dict__, "model": model})
        r = fit(g, cfg, prob)
        keys = ("roc", "ap") if task == "lp" else ("acc", "f1", "f1_macro")
        assert all(0.0 <= r.test[k] <= 1.0 and 0.0 <= r.val[k] <= 1.0 for k in keys), model
        assert 1 <= r.best_epoch <= r.epochs <= 6 and r.sec_per_epoch > 0
        assert fit(g, cfg, prob).test == r.test, f"{model} is not deterministic"


def test_nc_fixed_planetoid_and_cli(
    data_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "rows.json"
    args = ["--data-dir", str(data_dir), "--seeds", "2", "--epochs", "3", "--json", str(out)]
    assert (
        main(["nc", "--dataset", "cora", "--protocol", "fixed", "--model", "gcn,dhgc-ball", *args])
        == 0
    )
    assert main(["lp", "--dataset", "disease_lp", "--model", "mlp", *args]) == 0
    rows = json.loads(out.read_text())
    assert [r["model"] for r in rows] == ["gcn", "dhgc-ball", "mlp"]
    assert rows[0]["f1"]["n"] == 2 and 0 <= rows[2]["roc"]["mean"] <= 1
    assert [run["seed"] for run in rows[0]["runs"]] == [0, 1]  # each seed kept
    assert rows[0]["runs"][1]["test"]["f1"] <= 1 and rows[0]["runs"][1]["epochs"] <= 3
    assert main(["nc", "--dataset", "disease_nc", "--model", "mlp", *args]) == 2  # no feats
    assert "--no-feats" in capsys.readouterr().err
    assert (
        main(["lp", "--dataset", "disease_lp", "--model", "mlp", "--first-seed", "5", *args]) == 0
    )
    assert [run["seed"] for run in json.loads(out.read_text())[-1]["runs"]] == [5, 6]
    capsys.readouterr()
    assert main(["report", str(out)]) == 0
    table = capsys.readouterr().out.splitlines()
    assert len(table) == 6 and table[4].startswith("| disease_lp | lp | hgcn | mlp | roc ")
    assert main(["leak", "--data-dir", str(data_dir)]) == 0
    assert main(["check", "--data-dir", str(data_dir)]) == 0
    text = capsys.readouterr().out
    assert "airport labels per class: [15, 15, 15, 15]" in text and "pubmed: missing" in text
    assert "disease_lp: 40 nodes, 39 edges" in text and "delta 0.0" in text  # a tree
    tuned = ["lp", "--dataset", "disease_lp", "--model", "mlp", "--tune", "--tune-seeds", "1"]
    assert main([*tuned, *args]) == 0
    text = capsys.readouterr().out
    assert text.count("  tune mlp: dropout") == 6 and "  tuned mlp: dropout" in text
    best = json.loads(out.read_text())[-1]["config"]  # the grid point it chose, kept
    assert (best["dropout"], best["weight_decay"]) in itertools.product(*TUNE_GRID.values())


def test_gcn_norm_reaches_the_layers(
    data_dir: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """``--gcn-norm`` overrides the protocol's normalisation in every weighted layer (flat
    GCN, ``HGCNConv``, ``LorentzConv``: ``row`` is their ``normalize="mean"``) and is
    recorded in the rows; without it each protocol keeps its own (``hgcn``: row, ``fixed``:
    sym); a bad value is named."""
    import examples.graphs.train as train
    from examples.graphs.models import GCNLayer
    from hypergeo.nn import HGCNConv, LorentzConv

    built: list[torch.nn.Module] = []

    def spy(name: str, spec: ModelSpec) -> torch.nn.Module:
        built.append(build_model(name, spec))
        return built[-1]

    monkeypatch.setattr(train, "build_model", spy)
    out = tmp_path / "rows.json"
    models = "hgcn-ball,hgcn-hyperboloid,hybonet,gcn"
    args = ["lp", "--data-dir", str(data_dir), "--dataset", "disease_lp", "--model", models]
    args += ["--seeds", "1", "--epochs", "2", "--json", str(out)]
    for protocol, flag, want in (
        ("fixed", ["--gcn-norm", "row"], "row"),
        ("hgcn", ["--gcn-norm", "sym"], "sym"),
        ("fixed", [], "sym"),
        ("hgcn", [], "row"),
    ):
        built.clear()
        assert main([*args, "--protocol", protocol, *flag]) == 0
        norms = [
            m.normalize if isinstance(m, (HGCNConv, LorentzConv)) else m.norm
            for model in built
            for m in model.modules()
            if isinstance(m, (HGCNConv, LorentzConv, GCNLayer))
        ]
        assert norms == [{"row": "mean", "sym": "sym"}[want]] * 6 + [want] * 2, (protocol, flag)
        rows = json.loads(out.read_text())[-4:]
        assert [r["config"]["gcn_norm"] for r in rows] == [want] * 4
    capsys.readouterr()
    with pytest.raises(SystemExit):
        main([*args, "--gcn-norm", "mean"])
    assert "argument --gcn-norm: invalid choice: 'mean'" in capsys.readouterr().err
    with pytest.raises(ValueError, match="gcn_norm must be one of"):
        Config(gcn_norm="mean")
    with pytest.raises(ValueError, match="gcn_norm must be one of"):
        ModelSpec(in_dim=3, gcn_norm="mean")


def test_registry_lists_every_model() -> None:
    assert set(TODAY) < set(MODELS)
    for aggr in ("", "-att", "-mid"):
        for m in ("ball", "hyperboloid"):
            assert {f"hgcn-{m}{aggr}", f"hgcn-{m}{aggr}-learnable-c"} <= set(MODELS)


def test_flat_baselines_against_dense_formulas() -> None:
    """GCN: ``A_norm (x W) + b`` with ``A_norm`` the dense row / symmetric normalisation of
    ``A + I``; GAT: per-target attention weights sum to one (a one-hot feature recovers them)."""
    from examples.graphs.models import GATLayer, GCNLayer

    g = torch.Generator().manual_seed(0)
    n = 7
    e = torch.tensor([[0, 1, 1, 2, 3, 4], [1, 0, 2, 1, 4, 3]])  # node 5, 6 isolated
    x = torch.randn(n, 3, generator=g, dtype=torch.float64)
    a = torch.zeros(n, n, dtype=torch.float64)
    a[e[1], e[0]] = 1
    a = a + torch.eye(n, dtype=torch.float64)
    deg = a.sum(1)
    for norm, dense in (("row", a / deg[:, None]), ("sym", a / (deg[:, None] * deg).sqrt())):
        layer = GCNLayer(3, 2, 0.0, False, norm).double()
        want = dense @ layer.lin(x)
        assert torch.allclose(layer(x, e), want, atol=1e-12), norm
    gat = GATLayer(n, n, 1, 0.0, False).double()
    with torch.no_grad():
        gat.lin.weight.copy_(torch.eye(n))
        gat.bias.zero_()
    out = gat(torch.eye(n, dtype=torch.float64), e)  # row i: the attention over i's sources
    assert torch.allclose(out.sum(1), torch.ones(n, dtype=torch.float64))
    assert torch.equal(out > 0, a > 0)  # weights exactly on the neighbours and the node itself


def test_weight_decay_spares_learnable_curvatures(
    data_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``fit``'s optimiser decays every weight but the manifolds' own parameters (a learnable
    ``c``'s ``raw_c``: decay would pull ``c`` to ``softplus(0) = ln 2``), each once."""
    import examples.graphs.train as train
    from hypergeo.optim import RiemannianAdam

    seen: list[RiemannianAdam] = []

    def spy(*args: Any, **kwargs: Any) -> RiemannianAdam:
        seen.append(RiemannianAdam(*args, **kwargs))
        return seen[-1]

    monkeypatch.setattr(train, "RiemannianAdam", spy)
    built: list[torch.nn.Module] = []

    def build(name: str, spec: ModelSpec) -> torch.nn.Module:
        built.append(build_model(name, spec))
        return built[-1]

    monkeypatch.setattr(train, "build_model", build)
    data = load_dataset("disease_lp", data_dir)
    for model in ("hgcn-ball-learnable-c", "hgcn-ball"):
        train.fit(data, Config(task="lp", model=model, epochs=1, weight_decay=5e-4, seed=0))
        own = {
            id(p)
            for m in built[-1].modules()
            if isinstance(m, hypergeo.Manifold)
            for p in m.parameters()
        }
        decay = {id(p): g["weight_decay"] for g in seen[-1].param_groups for p in g["params"]}
        assert len(decay) == sum(len(g["params"]) for g in seen[-1].param_groups)
        assert set(decay) == {id(p) for p in built[-1].parameters()}
        assert {decay[i] for i in own} <= {0.0}
        assert bool(own) == ("learnable" in model)  # one raw_c per layer's curvature
        assert {d for i, d in decay.items() if i not in own} == {5e-4}
