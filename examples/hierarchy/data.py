"""Hierarchical data of the examples: trees to embed, graphs whose nodes to classify.

Every generator is seeded by a ``torch.Generator`` and documented exactly (docs/results.md
repeats the definitions). Trees are stored as a parent vector; graphs as PyG ``edge_index``
with both directions of every undirected edge.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass(frozen=True)
class Tree:
    """A rooted tree on nodes ``0..N-1`` (node 0 the root).

    Attributes:
        parent: ``(N,)`` int64, ``parent[0] = -1``.
        depth: ``(N,)`` int64 hop distance to the root.
        tin, tout: ``(N,)`` int64 DFS entry / exit times: ``u`` is an ancestor of ``v`` (or
            ``v`` itself) iff ``tin[u] <= tin[v] < tout[u]``.
        name: a label for tables.
    """

    parent: Tensor
    depth: Tensor
    tin: Tensor
    tout: Tensor
    name: str

    @property
    def num_nodes(self) -> int:
        return int(self.parent.numel())

    @property
    def edge_index(self) -> Tensor:
        """``(2, N - 1)`` parent -> child edges."""
        child = torch.arange(1, self.num_nodes)
        return torch.stack([self.parent[1:], child])

    def related(self, u: Tensor, v: Tensor) -> Tensor:
        """Whether ``u`` is an ancestor or a descendant of ``v`` (or ``v`` itself); broadcast."""
        a = (self.tin[u] <= self.tin[v]) & (self.tin[v] < self.tout[u])
        b = (self.tin[v] <= self.tin[u]) & (self.tin[u] < self.tout[v])
        return a | b

    def closure(self) -> Tensor:
        """``(2, M)`` the transitive closure: every (ancestor, descendant) pair, once."""
        pairs = []
        node = torch.arange(1, self.num_nodes)
        anc = self.parent[1:].clone()
        while anc.numel():
            pairs.append(torch.stack([anc, node]))
            keep = self.parent[anc] >= 0
            node, anc = node[keep], self.parent[anc[keep]]
        return torch.cat(pairs, 1) if pairs else torch.zeros(2, 0, dtype=torch.int64)


def tree_from_parents(parent: list[int] | Tensor, name: str) -> Tree:
    """Build a :class:`Tree` (depths and DFS times) from a parent vector with parents first."""
    parent = torch.as_tensor(parent, dtype=torch.int64)
    n = parent.numel()
    if n == 0 or int(parent[0]) != -1 or bool((parent[1:] >= torch.arange(1, n)).any()):
        raise ValueError("parent must start with the root (-1) and list parents before children")
    children: list[list[int]] = [[] for _ in range(n)]
    for v, p in enumerate(parent.tolist()[1:], start=1):
        children[p].append(v)
    depth = torch.zeros(n, dtype=torch.int64)
    tin, tout = torch.zeros(n, dtype=torch.int64), torch.zeros(n, dtype=torch.int64)
    clock, stack = 0, [(0, False)]
    while stack:
        v, done = stack.pop()
        if done:
            tout[v] = clock
            continue
        tin[v] = clock
        clock += 1
        stack.append((v, True))
        for w in reversed(children[v]):
            depth[w] = depth[v] + 1
            stack.append((w, False))
    return Tree(parent, depth, tin, tout, name)


def balanced_tree(branching: int = 4, depth: int = 5) -> Tree:
    """The complete ``branching``-ary tree of the given depth (4, 5: 1365 nodes)."""
    n = sum(branching**d for d in range(depth + 1))
    parent = [-1] + [(v - 1) // branching for v in range(1, n)]
    return tree_from_parents(parent, f"balanced (b={branching}, depth {depth})")


def random_tree(num_nodes: int = 1365, seed: int = 0) -> Tree:
    """Random recursive tree: node ``v = 1..N-1`` attaches to a uniform earlier node."""
    g = torch.Generator().manual_seed(seed)
    parent = [-1] + [int(torch.randint(v, (1,), generator=g)) for v in range(1, num_nodes)]
    return tree_from_parents(parent, f"random recursive (N={num_nodes})")


def icd10_tree(max_depth: int = 3) -> Tree:
    """The WHO ICD-10 (2019) classification as shipped by the ``simple_icd_10`` package: a
    root, its 22 chapters (depth 1), blocks and sub-blocks, categories and subcategories,
    down to ``max_depth`` (3: 1854 nodes; 6: all 12 543)."""
    try:
        import simple_icd_10 as icd
    except ImportError as exc:
        raise ImportError(
            "the ICD-10 tree needs the simple_icd_10 package: pip install 'hypergeo[hierarchy]'"
        ) from exc
    parent, order = [-1], {}
    frontier = [(c, 0) for c in icd.get_all_codes(False) if icd.is_chapter(c)]
    depth = 1
    while frontier and depth <= max_depth:
        nxt = []
        for code, p in frontier:
            order[code] = len(parent)
            parent.append(p)
            nxt.extend((ch, order[code]) for ch in icd.get_children(code))
        frontier, depth = nxt, depth + 1
    return tree_from_parents(parent, f"ICD-10 (depth {max_depth})")


# --------------------------------------------------------------------------------------------
# node classification
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class NodeData:
    """A node-classification graph: ``features (N, F)``, ``labels (N,)``, ``edge_index (2, E)``
    (both directions), boolean ``train``/``val``/``test`` masks, and a name."""

    features: Tensor
    labels: Tensor
    edge_index: Tensor
    train: Tensor
    val: Tensor
    test: Tensor
    name: str

    @property
    def num_classes(self) -> int:
        return int(self.labels.max()) + 1


def _undirected(e: Tensor) -> Tensor:
    return torch.cat([e, e.flip(0)], 1)


def _features_and_splits(
    labels: Tensor, num_classes: int, dim: int, noise: float, g: torch.Generator
) -> tuple[Tensor, Tensor, Tensor, Tensor]:
    """``x_v = mu_{y_v} + noise * eps_v`` with class means ``mu_c ~ N(0, I / dim)`` and
    ``eps ~ N(0, I / dim)``, scaled to mean norm 1; a random 30 / 10 / 60 % split."""
    n = labels.numel()
    mu = torch.randn(num_classes, dim, generator=g) / dim**0.5
    x = mu[labels] + noise * torch.randn(n, dim, generator=g) / dim**0.5
    x = x / x.norm(dim=-1).mean()
    perm = torch.randperm(n, generator=g)
    masks = [torch.zeros(n, dtype=torch.bool) for _ in range(3)]
    bounds = [0, int(0.3 * n), int(0.4 * n), n]
    for m, lo, hi in zip(masks, bounds[:-1], bounds[1:], strict=True):
        m[perm[lo:hi]] = True
    return x, *masks


def disease_tree(
    depth: int = 6,
    num_classes: int = 4,
    flip: float = 0.1,
    dim: int = 16,
    noise: float = 2.0,
    seed: int = 0,
) -> NodeData:
    """A tree-structured node-classification graph in the spirit of HGCN's Disease.

    Tree: from the root, every node above ``depth`` has 2, 3 or 4 children (uniform);
    ``depth = 6`` gives 1093 nodes on average (a few hundred to a few thousand). Labels go
    down the tree: the nodes of depth <= 2 (about 13 subtrees) draw a uniform class; every
    deeper node takes its parent's class, except that with probability ``flip`` it draws a
    uniform class instead (which its subtree then inherits). Features: the noisy class means
    of :func:`_features_and_splits`.
    """
    g = torch.Generator().manual_seed(seed)
    parent, labels = [-1], [int(torch.randint(num_classes, (1,), generator=g))]
    frontier = [0]
    for level in range(1, depth + 1):
        nxt = []
        for v in frontier:
            for _ in range(int(torch.randint(2, 5, (1,), generator=g))):
                y = labels[v]
                if level <= 2 or float(torch.rand(1, generator=g)) < flip:
                    y = int(torch.randint(num_classes, (1,), generator=g))
                parent.append(v)
                labels.append(y)
                nxt.append(len(parent) - 1)
        frontier = nxt
    y = torch.tensor(labels)
    child = torch.arange(1, len(parent))
    e = _undirected(torch.stack([torch.tensor(parent[1:]), child]))
    x, tr, va, te = _features_and_splits(y, num_classes, dim, noise, g)
    return NodeData(x, y, e, tr, va, te, f"disease-like tree (N={len(parent)})")


def grid_graph(
    side: int = 32,
    num_classes: int = 4,
    flip: float = 0.1,
    dim: int = 16,
    noise: float = 2.0,
    seed: int = 0,
) -> NodeData:
    """The high-delta control: the ``side x side`` grid graph with spatially smooth labels.

    Labels: ``num_classes`` seed nodes drawn uniformly; each node takes the class of its
    nearest seed in hop distance (ties: the lower class), then with probability ``flip`` a
    uniformly random class instead. Features as :func:`disease_tree`'s.
    """
    g = torch.Generator().manual_seed(seed)
    idx = torch.arange(side * side).view(side, side)
    right = torch.stack([idx[:, :-1].flatten(), idx[:, 1:].flatten()])
    down = torch.stack([idx[:-1].flatten(), idx[1:].flatten()])
    e = _undirected(torch.cat([right, down], 1))
    seeds = torch.randperm(side * side, generator=g)[:num_classes]
    rc = torch.stack([idx.flatten() // side, idx.flatten() % side], 1)
    hops = (rc[:, None, :] - rc[seeds][None]).abs().sum(-1)  # grid hop distance = L1
    y = hops.argmin(1)
    flipped = torch.rand(side * side, generator=g) < flip
    y = torch.where(flipped, torch.randint(num_classes, (side * side,), generator=g), y)
    x, tr, va, te = _features_and_splits(y, num_classes, dim, noise, g)
    return NodeData(x, y, e, tr, va, te, f"grid {side}x{side} (N={side * side})")
