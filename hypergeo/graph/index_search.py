r"""Exact kNN through the KD-tree of :mod:`.index`: brute force within blocks of the tree, a
dual-tree traversal that proves which other leaves can still hold a neighbour, and an exact
re-rank of those.

Same contract as :func:`hypergeo.graph.search.search` (the exact ``k`` nearest by the ranking
score ``t``, ties aside), in time about ``O(M log M)`` for low-dimensional point sets instead
of ``O(N M)``, and memory ``O(N + M)`` (no ``N x M`` anything). With ``e = exclude_self``:

1. **Blocks.** The points are stored in the slot order of their trees, so a subtree is a
   contiguous block of ``BLOCK`` slots. Each block of queries is searched by
   :func:`.search.search` against one block of references (the same block when ``y`` is
   ``x``; else the reference subtree reached by descending towards the query block's centre):
   the certified matrix-product search, in its efficient regime (one batch element per
   block, no gather). An upper bound ``h_x`` of the score of each row's ``k``-th neighbour
   found, from the chart in float64 (:func:`.index.pair_upper_bound`), bounds its true
   ``k``-th score.
2. **Traversal.** Pairs of nodes ``(q, r)``, level by level from the roots, are kept while
   the box lower bound of ``t`` between them is below ``max h_x`` over ``q``'s queries, and
   dropped where ``r`` lies in the reference block that ``q``'s block was searched against.
   At the leaves, each pair ``(Q, R)`` is split into its rows: row ``x`` keeps ``R`` when the
   lower bound from the point ``x`` to ``R``'s box is below ``h_x``.
3. **Re-rank.** The points of the leaves kept by each row are scored exactly by the
   ranking's own re-rank (:meth:`~hypergeo.manifolds.ranking.Operands.candidates` of one
   :class:`~hypergeo.manifolds.ranking.Operands` over all points) and merged with the row's
   ``k`` from the blocks.

Why it is exact: a point outside both sets has ``t >= lb >= h_x >= t_k`` (``t_k`` the true
``k``-th score of the row): it can at most tie with the ``k``-th, and when it does, the
``k`` found in the block already realise ``t_k``. Every bound is rigorous for the exact
scores (:mod:`.index`), and the scores are the search's exact scores, so the result is the
brute force's up to the rounding of those scores (ties). Only speed depends on the
constants below.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from ..manifolds.ranking import IndexChart, NeighbourRanking, Operands
from . import index as I
from ._parallel import run_blocks, run_pinned, workers
from .search import search
from .select import select_k

__all__ = ["ALGORITHMS", "check_algorithm", "index_search", "use_index"]

#: Node pairs a traversal chunk may hold before the search falls back to brute force (a
#: cloud the tree cannot partition: thousands of coincident points on the hyperboloid, whose
#: chart bounds are never exactly 0).
PAIR_BUDGET = 2**24
#: Chart dimensions up to which the traversal splits down to the query rows (each row then
#: re-ranks only the points it can still use); above, the candidate sets are so large that
#: each query block is searched against the union of its candidate leaves instead.
ROW_DIMS = 3
#: The values of the ``algorithm`` argument of :func:`hypergeo.knn` (scikit-learn's names).
ALGORITHMS = ("auto", "brute", "kd_tree")
#: ``algorithm="auto"`` takes the KD-tree from this many reference points per batch element
#: on, by the chart's dimension, and never in another dimension (measured with
#: benchmarks/knn_crossover.py, docs/performance.md: the first size where the tree was faster
#: at 1 and 2 threads; in 5-D it only broke even up to 131072 points, so brute force there).
CROSSOVER = {1: 4096, 2: 4096, 3: 8192, 4: 32768}

#: Query slots per block of the brute-force stage (a subtree: a power of two times the leaf).
BLOCK = 256
#: Reference slots each query block is searched against in the brute-force stage.
REF_BLOCK = 256
#: Query slots per chunk of the traversal (bounds its memory).
QUERY_CHUNK = 2**14
#: Candidate points per sub-block of the re-rank and of the bounds (their tensors stay within
#: a few hundred KiB: on a CPU a large allocation costs page faults on every operation).
RERANK_PAIRS = 2**16
#: Row tests per sub-block of the split of leaf pairs into rows (same reason: measured
#: 70 ns per test at 2^15, 460 ns at 2^17 on the shared CPU box).
COLLECT_PAIRS = 2**15


def check_algorithm(algorithm: object) -> str:
    """``algorithm`` if it is one of :data:`ALGORITHMS`, else ``ValueError``."""
    if not isinstance(algorithm, str) or algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm must be one of {ALGORITHMS}, got {algorithm!r}")
    return algorithm


def use_index(algorithm: str, ranking: NeighbourRanking, x: Tensor, y: Tensor) -> bool:
    """Whether a search of ``x: (B, N, n)`` against ``y: (B, M, n)`` takes the KD-tree:
    always for ``"kd_tree"`` (``ValueError`` if the model has no
    :meth:`~hypergeo.manifolds.ranking.NeighbourRanking.index_chart`), never for
    ``"brute"``; for ``"auto"`` when the chart's dimension is in :data:`CROSSOVER` and ``M``
    reaches its entry (brute force is faster below, and in higher dimension at any size)."""
    if algorithm == "brute" or (algorithm == "auto" and y.shape[1] < min(CROSSOVER.values())):
        return False
    chart = ranking.index_chart(x[:, :1], y[:, :1])  # one point: the chart's dimension
    if chart is None:
        if algorithm == "kd_tree":
            raise ValueError(
                "algorithm='kd_tree' needs a manifold with an index chart (PoincareBall, "
                "SphereProjection, Lorentz, Euclidean), got a ranking "
                f"{type(ranking).__name__} without one"
            )
        return False
    if algorithm == "kd_tree":
        return True
    crossover = CROSSOVER.get(chart.zy.shape[-1])
    return crossover is not None and y.shape[1] >= crossover and x.shape[1] >= 64


def _rows(t: Tensor, b: Tensor, i: Tensor) -> Tensor:
    """``t[b, i]`` for ``t: (B, n, ...)`` and index tensors ``b, i`` of one shape, by one
    ``index_select`` on the flattened rows."""
    flat = t.reshape(t.shape[0] * t.shape[1], *t.shape[2:])
    return flat.index_select(0, (b * t.shape[1] + i).reshape(-1)).view(*i.shape, *t.shape[2:])


def _take(t: Tensor, j: Tensor) -> Tensor:
    """``t`` flattened over its leading axes, at the flat indices ``j``: ``t: (B, n, ...)``
    -> ``(*j.shape, ...)``, one ``index_select`` of whole rows."""
    flat = t.reshape(-1, *t.shape[2:])
    return flat.index_select(0, j.reshape(-1)).view(*j.shape, *t.shape[2:])


def _batch_ids(B: int, n: int, device: torch.device) -> Tensor:
    return torch.arange(B, device=device).view(B, 1).expand(B, n)


def _slot_order(t: Tensor, tree: I.KDTree) -> Tensor:
    """``t: (B, M, ...)`` in the tree's slot order ``(B, slots, ...)`` (padding: point 0)."""
    B, M = t.shape[:2]
    o = torch.where(tree.order < M, tree.order, 0)
    return _rows(t, _batch_ids(B, o.shape[1], t.device), o)


def _levels(tree: I.KDTree, slots: int) -> int:
    """The level whose nodes hold ``slots`` slots (the root if the tree is smaller)."""
    return max(0, tree.depth - max(0, round(math.log2(max(1, slots // tree.leaf)))))


def index_search(
    x: Tensor,
    y: Tensor,
    k: int,
    ranking: NeighbourRanking,
    exclude_self: bool,
    y_valid: Tensor | None = None,
    x_valid: Tensor | None = None,
    leaf_size: int | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """The ``k`` nearest ``y`` of each ``x`` through a KD-tree: ``(idx, aux, t)``, all ``(B,
    N, k)``, as :func:`hypergeo.graph.search.search` (same arguments, detached points, the
    ranking must have an :meth:`~hypergeo.manifolds.ranking.NeighbourRanking.index_chart`).
    ``x_valid: (B, N)`` bool: only those query rows are searched (the others hold index 0,
    score ``inf``). ``leaf_size``: slots per leaf (default :data:`.index.LEAF_SIZE`).
    Requires ``k <= M - exclude_self``."""
    B, N, _ = x.shape
    dev = x.device
    leaf_size = I.LEAF_SIZE if leaf_size is None else leaf_size
    nw = workers(dev)
    # small operations on pinned one-thread workers, independent chunks handed out to all of
    # them (torch's own threads would wait for a thread descheduled by a busy core, measured
    # 10-100x slower on small tensors; see ._parallel)
    s = run_pinned(
        lambda: _Search.start(x, y, k, ranking, exclude_self, y_valid, x_valid, leaf_size), nw
    )
    if s is None:
        out = torch.zeros(B, N, k, dtype=torch.int64, device=dev)
        out_aux = torch.zeros(B, N, k, dtype=x.dtype, device=dev)
        return out, out_aux, torch.full((B, N, k), math.inf, dtype=x.dtype, device=dev)
    s.blocks(nw)
    try:
        s.traverse(nw)
    except _DegenerateError:
        return search(x, y, k, ranking, exclude_self, None, y_valid)
    s.rerank(nw)
    return run_pinned(s.results, nw)


class _DegenerateError(Exception):
    """The traversal exceeded :data:`PAIR_BUDGET`."""


class _Pairs:
    """Node pairs ``(b, q, r)`` of the traversal, grouped by ``(b, q)`` in increasing order."""

    def __init__(self, b: Tensor, q: Tensor, r: Tensor) -> None:
        self.b, self.q, self.r = b, q, r

    def __len__(self) -> int:
        return self.q.numel()

    def groups(self, width: int) -> tuple[Tensor, Tensor, Tensor]:
        """``(start, size, rank)`` of each pair's ``(b, q)`` group (``q < width``)."""
        _, inv, counts = torch.unique_consecutive(
            self.b * width + self.q, return_inverse=True, return_counts=True
        )
        start = (torch.cumsum(counts, 0) - counts)[inv]
        return start, counts[inv], torch.arange(len(self), device=self.q.device) - start

    def take(self, keep: Tensor) -> _Pairs:
        return _Pairs(self.b[keep], self.q[keep], self.r[keep])

    def slice(self, a: int, z: int) -> _Pairs:
        return _Pairs(self.b[a:z], self.q[a:z], self.r[a:z])


class _Search:
    """One :func:`index_search`: the trees, the points in slot order and the results per
    query slot (``idx`` reference slots, ``aux``, ``t``: ``(B, query slots, k)``)."""

    def __init__(
        self,
        x: Tensor,
        y: Tensor,
        k: int,
        ranking: NeighbourRanking,
        exclude_self: bool,
        chart: IndexChart,
        tq: I.KDTree,
        tr: I.KDTree,
        same: bool,
    ) -> None:
        self.k, self.ranking, self.exclude_self = k, ranking, exclude_self
        self.chart, self.tq, self.tr, self.same = chart, tq, tr, same
        self.B, self.N, self.M = x.shape[0], x.shape[1], y.shape[1]
        dev = x.device
        self.ys = _slot_order(y, tr)
        self.xs = self.ys if same else _slot_order(x, tq)
        Sq = tq.slots
        self.idx = torch.zeros(self.B, Sq, k, dtype=torch.int64, device=dev)
        self.aux = torch.zeros(self.B, Sq, k, dtype=x.dtype, device=dev)
        self.t = torch.full((self.B, Sq, k), math.inf, dtype=x.dtype, device=dev)
        # the reference slot of each query's own point, flat over the batch (-1: none)
        self.own: Tensor | None = None
        base = (torch.arange(self.B, device=dev) * tr.slots).view(-1, 1)
        if exclude_self and same:
            self.own = (torch.arange(Sq, device=dev) + base).reshape(-1)
        elif exclude_self:
            inv = torch.empty(self.B, self.M + 1, dtype=torch.int64, device=dev)
            ar = torch.arange(tr.slots, device=dev).expand(self.B, tr.slots)
            inv.scatter_(1, tr.order.clamp_max(self.M), ar)
            mine = tq.order < self.M
            slot = _rows(inv, _batch_ids(self.B, Sq, dev), torch.where(mine, tq.order, 0))
            self.own = torch.where(mine, slot + base, -1).reshape(-1)
        # the query and reference blocks (levels of the two trees) and their pairing
        self.lq = _levels(tq, BLOCK)
        self.lr = _levels(tr, REF_BLOCK)
        self.partner = self._partners()  # (B, 2^lq) reference node of each query block
        # the level where the traversal stops splitting the query side
        self.qstop = tq.depth if tq.z.shape[-1] <= ROW_DIMS else self.lq

    @classmethod
    def start(
        cls,
        x: Tensor,
        y: Tensor,
        k: int,
        ranking: NeighbourRanking,
        exclude_self: bool,
        y_valid: Tensor | None,
        x_valid: Tensor | None,
        leaf_size: int,
    ) -> _Search | None:
        """The chart and the trees of a search (``None`` if there is nothing to search)."""
        chart = ranking.index_chart(x, y)
        if chart is None:
            raise ValueError(
                f"{type(ranking).__name__} has no index chart: use the brute-force search"
            )
        if x.shape[0] == 0 or x.shape[1] == 0 or y.shape[1] == 0:
            return None
        tr = I.build(chart.zy, chart.wy, y_valid, leaf_size)
        same = y is x and (x_valid is y_valid or (x_valid is None and y_valid is None))
        tq = tr if same else I.build(chart.zx, chart.wx, x_valid, leaf_size)
        return cls(x, y, k, ranking, exclude_self, chart, tq, tr, same)

    def results(self) -> tuple[Tensor, Tensor, Tensor]:
        """``(idx, aux, t): (B, N, k)`` in the order of the points (``idx`` indices into
        ``y``): each point's row read from its query slot (one gather per tensor); rows of
        invalid queries hold index 0, ``aux`` 0 and score ``inf``."""
        tq, tr, k, B, N, M = self.tq, self.tr, self.k, self.B, self.N, self.M
        dev = self.t.device
        Sq = tq.slots
        # the flat query slot of every point (each of the N points has one slot)
        inv = torch.empty(B, N + 1, dtype=torch.int64, device=dev)
        inv.scatter_(1, tq.order, torch.arange(Sq, device=dev).expand(B, Sq))  # padding -> N
        src = (inv[:, :N] + (torch.arange(B, device=dev) * Sq).view(B, 1)).reshape(-1)
        flat = self.idx.view(-1, k).index_select(0, src)  # reference slots, per batch element
        flat += (torch.arange(B, device=dev) * tr.slots).repeat_interleave(N).view(-1, 1)
        out = tr.order.reshape(-1).index_select(0, flat.view(-1)).view(B, N, k)
        out = out.clamp_max_(M - 1)
        out_aux = self.aux.view(-1, k).index_select(0, src).view(B, N, k)
        out_t = self.t.view(-1, k).index_select(0, src).view(B, N, k)
        mine = _rows(tq.valid, _batch_ids(B, N, dev), inv[:, :N])  # the searched rows
        if not bool(mine.all()):
            gone = ~mine.unsqueeze(-1)
            out.masked_fill_(gone, 0)
            out_aux.masked_fill_(gone, 0.0)
            out_t.masked_fill_(gone, math.inf)
        return out, out_aux, out_t

    # ---------------------------------------------------------------------------- blocks

    def _partners(self) -> Tensor:
        """The reference node (level ``lr``) searched against each query block: the block
        itself when the trees are one, else the node reached from the root by descending
        towards the query block's centre."""
        tq, tr = self.tq, self.tr
        B, nb = self.B, 1 << self.lq
        dev = tq.lo.device
        nodes = torch.arange(nb, device=dev) + nb
        if self.same:  # the block's ancestor at the reference level
            return (nodes >> max(0, self.lq - self.lr)).expand(B, nb)
        lo, hi = tq.lo[:, nb : 2 * nb], tq.hi[:, nb : 2 * nb]  # (B, nb, Dz)
        centre = torch.where(torch.isfinite(lo) & torch.isfinite(hi), 0.5 * (lo + hi), 0.0)
        base = (torch.arange(B, device=dev) * tr.count.shape[1]).view(B, 1)
        node = torch.ones(B, nb, dtype=torch.int64, device=dev)
        for _ in range(self.lr):
            c0 = 2 * node
            g = []
            for c in (c0, c0 + 1):
                j = c + base
                gap = torch.maximum(_take(tr.lo, j) - centre, centre - _take(tr.hi, j))
                far = gap.clamp_min(0.0).square().sum(dim=-1)
                g.append(torch.where(_take(tr.count, j) > 0, far, math.inf))
            node = c0 + (g[1] < g[0])
        return node

    def blocks(self, nw: int) -> None:
        """Stage 1: every query block against its reference block, and the bounds ``hi``."""
        tq, tr, k, B = self.tq, self.tr, self.k, self.B
        e = int(self.exclude_self)
        nb, nrb = 1 << self.lq, 1 << self.lr
        wq, wr = tq.slots >> self.lq, tr.slots >> self.lr
        dev = tq.lo.device
        first = (self.partner - nrb) * wr  # (B, nb) first reference slot of each partner
        per = max(1, 2**20 // max(1, wq * wr))  # blocks per call: 4 MiB of scores
        n = self.xs.shape[-1]

        def run(b0: int) -> None:
            b1 = min(B * nb, b0 + per)
            blk = torch.arange(b0, b1, device=dev)
            bb, qb = blk // nb, blk % nb
            xb = self.xs.reshape(B * nb, wq, n)[b0:b1]
            rb = bb * nrb + (self.partner[bb, qb] - nrb)
            yb = self.ys.reshape(B * nrb, wr, n).index_select(0, rb)
            vb = tr.valid.reshape(B * nrb, wr).index_select(0, rb)
            cols = None
            if self.own is not None and not (self.same and self.lr == self.lq):
                start = (bb * tr.slots + first[bb, qb]).view(-1, 1)
                rs = self.own.view(B * nb, wq)[b0:b1] - start
                inside = (rs >= 0) & (rs < wr) & (self.own.view(B * nb, wq)[b0:b1] >= 0)
                yb = torch.cat([yb, yb[:, :1]], dim=1)  # a padding column: no self
                vb = torch.cat([vb, vb.new_zeros(vb.shape[0], 1)], dim=1)
                cols = torch.where(inside, rs, wr)
            kk = min(k, yb.shape[1] - e)
            if kk < 1:
                return
            if cols is None and bool(vb.all()):  # no padding here: no mask pass over the scores
                vb = None
            idx, aux, t = search(xb, yb, kk, self.ranking, self.exclude_self, None, vb, cols)
            # the padding column (a row with fewer than k candidates: score inf) -> a slot
            # of the block, so that every index stays in range
            idx = idx.clamp_max_(wr - 1) + first[bb, qb].view(-1, 1, 1)
            rows = slice(b0 * wq, b1 * wq)
            self.idx.view(B * tq.slots, k)[rows, :kk] = idx.view(-1, kk)
            self.aux.view(B * tq.slots, k)[rows, :kk] = aux.view(-1, kk)
            self.t.view(B * tq.slots, k)[rows, :kk] = t.view(-1, kk)

        run_blocks(run, range(0, B * nb, per), nw)
        self.hi = torch.empty(B * tq.slots, dtype=tq.z.dtype, device=dev)
        step = max(1, RERANK_PAIRS // k)
        run_blocks(self._upper, range(0, B * tq.slots, step), nw)

    def _upper(self, r0: int) -> None:
        """``hi[r0 : r0 + step]``: an upper bound of the largest exact score of each row to
        the ``k`` found (``inf`` where fewer than ``k``), from the chart in its dtype."""
        ch, tq, tr, k, B = self.chart, self.tq, self.tr, self.k, self.B
        Sq, Sr = tq.slots, tr.slots
        r1 = min(B * Sq, r0 + max(1, RERANK_PAIRS // k))
        rows = torch.arange(r0, r1, device=tq.z.device)
        j = self.idx.view(-1, k)[r0:r1] + (rows // Sq * Sr).view(-1, 1)  # (n, k) flat
        me = rows.repeat_interleave(k).view(-1, k)
        wx = None if ch.wx is None else _take(tq.w, me)  # type: ignore[arg-type]
        wy = None if ch.wy is None else _take(tr.w, j)  # type: ignore[arg-type]
        ub = I.pair_upper_bound(_take(tq.z, me), wx, _take(tr.z, j), wy, ch)
        t = self.t.view(-1, k)[r0:r1]
        self.hi[r0:r1] = torch.where(torch.isfinite(t), ub, math.inf).amax(dim=-1)

    # ------------------------------------------------------------------------- traversal

    def traverse(self, nw: int) -> None:
        """Stage 2: the traversal with the bounds of the blocks, in chunks of query
        subtrees (handed out to the workers); collects the pairs (row, reference point) to
        re-rank, per chunk."""
        pairs, lc = run_pinned(self._top, nw)
        tq, tr, B = self.tq, self.tr, self.B
        width = 2 << tq.depth
        per = max(1, QUERY_CHUNK // (tq.slots >> lc))  # query nodes of level lc per chunk
        keys = pairs.b * width + pairs.q
        chunks = []
        for j in range(0, B << lc, per):  # consecutive nodes: a contiguous range of slots
            j1 = min(B << lc, j + per)
            lo_key = (j >> lc) * width + (1 << lc) + (j & ((1 << lc) - 1))
            hi_key = ((j1 - 1) >> lc) * width + (1 << lc) + ((j1 - 1) & ((1 << lc) - 1))
            chunks.append((lo_key, hi_key))
        ends = torch.tensor(chunks, dtype=keys.dtype, device=keys.device).view(-1, 2)
        lo = torch.searchsorted(keys, ends[:, 0].contiguous()).tolist()
        hi = torch.searchsorted(keys, ends[:, 1].contiguous(), right=True).tolist()
        spans = list(zip(lo, hi, strict=True))
        self.found: list[tuple[Tensor, Tensor] | None] = [None] * len(spans)

        def run(i: int) -> None:
            a, z = spans[i]
            if a == z:
                return
            chunk = pairs.slice(a, z)
            for level in range(lc, max(self.qstop, tr.depth)):
                chunk = self._step(chunk, min(level, self.qstop), min(level, tr.depth))
            if self.qstop < tq.depth:
                self._union(chunk)
                return
            step = max(1, COLLECT_PAIRS // tq.leaf)
            parts = [self._collect(chunk.slice(c0, c0 + step)) for c0 in range(0, len(chunk), step)]
            parts = [p for p in parts if p is not None]
            if parts:  # sorted by row within the chunk; the chunks' rows are increasing ranges
                row = torch.cat([p[0] for p in parts])
                slot = torch.cat([p[1] for p in parts])
                order = torch.argsort(row, stable=True)
                self.found[i] = (row.index_select(0, order), slot.index_select(0, order))

        run_blocks(run, range(len(spans)), nw)

    def _top(self) -> tuple[_Pairs, int]:
        """The node bounds ``tau`` and the pairs of the levels above the chunks."""
        tq, tr, B = self.tq, self.tr, self.B
        dev = tq.lo.device
        nq = tq.num_leaves
        # tau: the largest bound of the rows of each query node (-inf: no valid row), divided
        # by the row's own weight: t / W_x ranks like t for a fixed query, and the node
        # bounds then need no query weight (whose spread over a large node would loosen them)
        self.h = torch.where(tq.valid.reshape(-1), self.hi, -math.inf)
        hn = self.h
        if self.chart.wx is not None:
            u = torch.finfo(hn.dtype).eps
            hn = hn / tq.w.reshape(-1) * (1 + 4 * u)  # type: ignore[union-attr]
        self.hn = hn
        tau = torch.empty(B, 2 * nq, dtype=self.hi.dtype, device=dev)
        tau[:, nq:] = hn.view(B, nq, tq.leaf).amax(dim=-1)
        for level in range(tq.depth - 1, -1, -1):
            a, z = 1 << level, 2 << level
            tau[:, a:z] = tau[:, z : 2 * z].view(B, a, 2).amax(dim=-1)
        self.tau = tau.reshape(-1)
        self._h_sorted, self._h_order = hn.view(B * nq, tq.leaf).sort(dim=-1)
        # the leaves as records for the point tests: (B nr, Lr, Dz), (B nr, Lr)
        nr, Lr = tr.num_leaves, tr.leaf
        self._leaf_records = tr.z.reshape(B * nr, Lr, -1)
        self._leaf_w = None if tr.w is None else tr.w.reshape(B * nr, Lr)
        self._leaf_valid = tr.valid.reshape(B * nr, Lr)
        ones = torch.ones(B, dtype=torch.int64, device=dev)
        pairs = _Pairs(torch.arange(B, device=dev), ones, ones.clone())
        pairs = pairs.take((tq.count[:, 1] > 0) & (tr.count[:, 1] > 0) & (tau[:, 1] > -math.inf))
        pairs = pairs.take(self._outside(pairs.b, pairs.q, pairs.r, 0, 0))
        lc = min(_levels(tq, QUERY_CHUNK), self.qstop)
        for level in range(lc):
            pairs = self._step(pairs, level, min(level, tr.depth))
        return pairs, lc

    def _step(self, p: _Pairs, lq: int, lr: int) -> _Pairs:
        """The children pairs of ``p`` (at levels ``lq``, ``lr``) that can hold a neighbour
        not searched yet, in grouped order."""
        tq, tr, ch = self.tq, self.tr, self.chart
        n, dev = len(p), p.q.device
        split_q, split_r = lq < self.qstop, lr < tr.depth
        fq, fr = 1 + split_q, 1 + split_r
        a = torch.arange(fq, device=dev).view(1, fq, 1)
        c = torch.arange(fr, device=dev).view(1, 1, fr)
        if split_q:
            start, size, rank = (t.view(n, 1, 1) for t in p.groups(2 << tq.depth))
            pos = fq * fr * start + a * (fr * size) + fr * rank + c  # grouped by the q child
        else:
            pos = fr * torch.arange(n, device=dev).view(n, 1, 1) + c
        pos = pos.expand(n, fq, fr).reshape(-1)
        m = pos.numel()
        q = (p.q.view(n, 1, 1) * fq + a).expand(n, fq, fr).reshape(-1)
        r = (p.r.view(n, 1, 1) * fr + c).expand(n, fq, fr).reshape(-1)
        b = p.b.view(n, 1, 1).expand(n, fq, fr).reshape(-1)
        b, q, r = (
            torch.empty(m, dtype=torch.int64, device=dev).scatter_(0, pos, t) for t in (b, q, r)
        )
        lq, lr = lq + split_q, lr + split_r
        jq = b * (2 << tq.depth) + q  # flat node ids
        jr = b * (2 << tr.depth) + r
        wr = None if ch.wy is None else _take(tr.wmin, jr)  # type: ignore[arg-type]
        lb = I.box_lower_bound(  # over the query weight: compared with tau (see _top)
            _take(tq.lo, jq), _take(tq.hi, jq), None, _take(tr.lo, jr), _take(tr.hi, jr), wr, ch
        )
        keep = lb < self.tau.index_select(0, jq)  # an empty node's bound is inf: never kept
        keep &= self._outside(b, q, r, lq, lr)
        out = _Pairs(b, q, r).take(keep)
        if len(out) > PAIR_BUDGET:
            raise _DegenerateError
        return out

    def _outside(self, b: Tensor, q: Tensor, r: Tensor, lq: int, lr: int) -> Tensor:
        """Whether the pairs ``(q, r)`` (levels ``lq``, ``lr``) are not inside the block that
        ``q``'s block was searched against in stage 1 (those points are in its ``k``)."""
        if lq < self.lq or lr < self.lr:
            return torch.ones_like(q, dtype=torch.bool)
        part = _rows(self.partner, b, (q >> (lq - self.lq)) - (1 << self.lq))
        return part != (r >> (lr - self.lr))

    def _collect(self, pairs: _Pairs) -> tuple[Tensor, Tensor] | None:
        """Split the leaf pairs ``(Q, R)`` into rows, then into points: row ``x`` of ``Q``
        keeps ``R`` when the bound from ``x`` to ``R``'s box is below ``h_x``, and a point
        ``y`` of ``R`` when the bound of the pair ``(x, y)`` is; appends the pairs ``(row,
        reference slot)`` (flat over the batch) to re-rank, or ``None``."""
        tq, tr, ch = self.tq, self.tr, self.chart
        dev = pairs.q.device
        Lq, Lr = tq.leaf, tr.leaf
        nq, nr = tq.num_leaves, tr.num_leaves
        n = len(pairs)
        ql = pairs.b * nq + pairs.q - nq  # flat query leaf
        node = pairs.b * (2 * nr) + pairs.r  # flat reference node
        # only the rows whose bound exceeds the pair's (their leaf's rows sorted by bound)
        jq = ql + (pairs.b + 1) * nq  # flat node id of the query leaf
        rlo, rhi = _take(tr.lo, node), _take(tr.hi, node)
        wr = None if ch.wy is None else _take(tr.wmin, node)  # type: ignore[arg-type]
        lbq = I.box_lower_bound(_take(tq.lo, jq), _take(tq.hi, jq), None, rlo, rhi, wr, ch)
        hs = self._h_sorted.index_select(0, ql)  # (n, Lq) ascending
        cnt = Lq - torch.searchsorted(hs, lbq.unsqueeze(-1), right=True).squeeze(-1)
        if int(cnt.sum()) == 0:
            return None
        pair = torch.repeat_interleave(torch.arange(n, device=dev), cnt)
        rank = torch.arange(pair.numel(), device=dev) - torch.repeat_interleave(
            torch.cumsum(cnt, 0) - cnt, cnt
        )
        local = (
            self._h_order.index_select(0, ql).view(-1).index_select(0, pair * Lq + (Lq - 1 - rank))
        )  # the rows of largest bound first
        row = ql.index_select(0, pair) * Lq + local  # flat query slot
        rlo, rhi = rlo.index_select(0, pair), rhi.index_select(0, pair)
        wr = None if wr is None else wr.index_select(0, pair)
        wx = None if ch.wx is None else _take(tq.w, row)  # type: ignore[arg-type]
        z = _take(tq.z, row)
        lb = I.box_lower_bound(z, z, wx, rlo, rhi, wr, ch)
        keep = (lb < self.h.index_select(0, row)).nonzero().squeeze(-1)  # h = -inf: invalid
        if keep.numel() == 0:
            return None
        # the kept (row, leaf) pairs, point by point: chart distances of the leaf's points
        row = row.index_select(0, keep)
        leaf = (pairs.b * nr + pairs.r - nr).index_select(0, pair.index_select(0, keep))
        m = row.numel()
        zl = self._leaf_records.index_select(0, leaf)  # (m, Lr, Dz)
        zx = _take(tq.z, row).unsqueeze(1)  # (m, 1, Dz)
        dist = torch.cdist(zx, zl, compute_mode="donot_use_mm_for_euclid_dist").view(m, Lr)
        wx = None if ch.wx is None else _take(tq.w, row).view(m, 1).expand(m, Lr)  # type: ignore[arg-type]
        wy = None if ch.wy is None else self._leaf_w.index_select(0, leaf)  # (m, Lr)
        lbp = I.distance_lower_bound(dist, wx, wy, ch, zl.shape[-1])
        good = lbp < self.hi.index_select(0, row).view(m, 1)
        good &= self._leaf_valid.index_select(0, leaf)
        if self.own is not None:  # the row's own point, by its position in the leaf
            mine = self.own.index_select(0, row) - leaf * Lr  # in [0, Lr) when in this leaf
            good &= torch.arange(Lr, device=dev) != mine.view(m, 1)
        good = good.view(-1).nonzero().squeeze(-1)
        pair_of, pos = good // Lr, good % Lr
        slot = leaf.index_select(0, pair_of) * Lr + pos  # flat reference slot
        return row.index_select(0, pair_of), slot

    def _union(self, pairs: _Pairs) -> None:
        """Higher dimension: each query block (level ``lq``) against the union of its
        candidate leaves ``pairs`` (block, reference leaf), by :func:`.search.search`,
        merged with the block's own search."""
        tq, tr, k = self.tq, self.tr, self.k
        if len(pairs) == 0:
            return
        dev = pairs.q.device
        nb, nr, Lr = 1 << self.lq, tr.num_leaves, tr.leaf
        wq = tq.slots >> self.lq
        blk = pairs.b * nb + (pairs.q - nb)  # flat query block
        leaf = pairs.b * nr + (pairs.r - nr)  # flat reference leaf
        blocks, count = torch.unique_consecutive(blk, return_counts=True)
        start = torch.cumsum(count, 0) - count
        by = torch.argsort(count, stable=True)
        blocks, count, start = blocks[by], count[by], start[by]
        cs = count.tolist()
        n = self.xs.shape[-1]
        ys = self.ys.reshape(-1, n)
        budget = max(1, 2**22 // wq)  # candidate columns per call
        i0 = 0
        while i0 < len(cs):
            i1 = min(len(cs), i0 + max(1, budget // (cs[i0] * Lr)))
            i1 = min(i1, i0 + max(1, budget // (cs[i1 - 1] * Lr)))
            w = cs[i1 - 1]
            g = i1 - i0
            j = torch.arange(w, device=dev)
            have = j.view(1, w) < count[i0:i1].view(g, 1)
            sel = leaf.index_select(
                0, (start[i0:i1].view(g, 1) + j).clamp_max(leaf.numel() - 1).view(-1)
            )
            sel = sel.view(g, w)
            cand = (sel.view(g, w, 1) * Lr + torch.arange(Lr, device=dev)).view(g, w * Lr)
            ok = have.repeat_interleave(Lr, dim=1) & _take(tr.valid, cand)
            cand = torch.cat([cand, cand[:, :1]], dim=1)  # a padding column: no self
            ok = torch.cat([ok, ok.new_zeros(g, 1)], dim=1)
            yc = _take(ys.unsqueeze(0), cand)
            bl = blocks[i0:i1]
            xb = self.xs.reshape(-1, wq, n).index_select(0, bl)
            rows = (bl.view(g, 1) * wq + torch.arange(wq, device=dev)).view(-1)  # flat slots
            cols = None
            if self.own is not None:
                own = self.own.index_select(0, rows).view(g, wq)  # flat reference slot
                hit = (sel.view(g, 1, w) == (own // Lr).view(g, wq, 1)) & have.view(g, 1, w)
                hit &= (own >= 0).view(g, wq, 1)
                pos = hit.to(torch.int8).argmax(dim=-1)
                cols = torch.where(hit.any(dim=-1), pos * Lr + own % Lr, w * Lr)
            kk = min(k, w * Lr + 1 - int(self.exclude_self))
            idx, aux, t = search(xb, yc, kk, self.ranking, self.exclude_self, None, ok, cols)
            flat = cand.gather(1, idx.view(g, -1)).view(-1, kk)
            local = flat - (rows // tq.slots * tr.slots).view(-1, 1)
            self._merge_k(rows, local, aux.view(-1, kk), t.view(-1, kk))
            i0 = i1

    def _merge_k(self, rows: Tensor, idx: Tensor, aux: Tensor, t: Tensor) -> None:
        """Merge ``(idx, aux, t): (n, c)`` (reference slots, scores) into the ``k`` of the
        flat query slots ``rows``: the ``k`` best of both."""
        k = self.k
        old_t = self.t.view(-1, k).index_select(0, rows)
        old_i = self.idx.view(-1, k).index_select(0, rows)
        old_a = self.aux.view(-1, k).index_select(0, rows)
        best, pos = select_k(torch.cat([old_t, t], dim=1), k)
        self.t.view(-1, k).index_copy_(0, rows, best)
        self.idx.view(-1, k).index_copy_(0, rows, torch.cat([old_i, idx], dim=1).gather(1, pos))
        self.aux.view(-1, k).index_copy_(0, rows, torch.cat([old_a, aux], dim=1).gather(1, pos))

    # -------------------------------------------------------------------------- re-rank

    def rerank(self, nw: int) -> None:
        """Stage 3: each row against the points it kept, scored by the ranking's exact
        re-rank (one :class:`Operands` over the rows and all reference points), merged with
        its ``k`` from the blocks, in sub-blocks of rows handed out to the workers."""
        found = [f for f in getattr(self, "found", []) if f is not None]
        self.found = []
        if not found:
            return
        row, cand = torch.cat([f[0] for f in found]), torch.cat([f[1] for f in found])

        def prepare() -> tuple[Operands, Tensor, Tensor, Tensor, list[int]]:
            rows, count = torch.unique_consecutive(row, return_counts=True)  # sorted by chunk
            start = torch.cumsum(count, 0) - count
            # the rows by count: contiguous runs of similar widths, each padded to its largest
            by = torch.argsort(count, stable=True)
            rows, count, start = rows[by], count[by], start[by]
            n = self.xs.shape[-1]
            x2 = self.xs.reshape(-1, n).index_select(0, rows).unsqueeze(0)
            ops = self.ranking.operands(x2, self.ys.reshape(1, -1, n))
            return ops, rows, count, start, count.tolist()

        ops, rows, count, start, cs = run_pinned(prepare, nw)
        spans = []
        i0 = 0
        while i0 < len(cs):
            i1 = min(len(cs), i0 + max(1, RERANK_PAIRS // cs[i0]))
            i1 = min(i1, i0 + max(1, RERANK_PAIRS // cs[i1 - 1]))
            spans.append((i0, i1))
            i0 = i1

        def run(span: tuple[int, int]) -> None:
            i0, i1 = span
            self._merge(ops, i0, i1, rows[i0:i1], cand, start[i0:i1], count[i0:i1], cs[i1 - 1])

        run_blocks(run, spans, nw)

    def _merge(
        self,
        ops: Operands,
        i0: int,
        i1: int,
        rows: Tensor,
        cand: Tensor,
        start: Tensor,
        count: Tensor,
        w: int,
    ) -> None:
        """Re-rank the flat query slots ``rows`` (rows ``i0:i1`` of ``ops``) against their
        ``count <= w`` flat reference slots ``cand[start : start + count]``, merged with
        their ``k``."""
        tq, tr = self.tq, self.tr
        dev = rows.device
        n = rows.numel()
        j = torch.arange(w, device=dev)
        have = j.view(1, w) < count.view(n, 1)
        c = cand.index_select(0, (start.view(n, 1) + j).clamp_max(cand.numel() - 1).view(-1))
        c = c.view(n, w)
        t, aux = ops.candidates(0, 1, i0, i1, c.unsqueeze(0))
        t, aux = t[0].masked_fill_(~have, math.inf), aux[0]
        self._merge_k(rows, c - (rows // tq.slots * tr.slots).view(n, 1), aux, t)
