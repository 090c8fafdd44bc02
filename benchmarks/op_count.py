"""Dispatched aten ops per forward + backward of issue 23's given-graph case, per manifold.

Run (from a tree's root, in each tree to compare)::

    PYTHONPATH=. python benchmarks/op_count.py

The case is ``speed_targets.py``'s ``DHGC given graph`` (two ``DHGC(16, 16, k=None)`` layers
over a 2665-node tree, forward + backward) on the ball, the hyperboloid and the flat twin. At
this size every op costs about its dispatch overhead, so the count tracks the time and, unlike
a timing, does not depend on the machine's load. A ``TorchDispatchMode`` counts every aten op
that reaches the kernels (views and the validation's reductions included) during the second
call (the first warms the caches); the table gives the total, the ``mul`` calls (the profile's
top row), and the split into the layers' three steps of one layer.
"""

from __future__ import annotations

import collections
import sys
from pathlib import Path

import torch
from torch.utils._python_dispatch import TorchDispatchMode

sys.path.insert(0, str(Path(__file__).resolve().parent))
from speed_targets import _given_graph, _tree


class _Count(TorchDispatchMode):
    def __init__(self) -> None:
        super().__init__()
        self.ops: collections.Counter[str] = collections.Counter()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):  # type: ignore[no-untyped-def]
        self.ops[func.overloadpacket.__name__] += 1
        return func(*args, **(kwargs or {}))


def count(fn) -> collections.Counter[str]:  # type: ignore[no-untyped-def]
    """The aten ops one call of ``fn`` dispatches (after one warm-up call)."""
    fn()
    with _Count() as c:
        fn()
    return c.ops


def steps(manifold: object) -> dict[str, int]:
    """Ops of one layer's transform, aggregation and update, forward + backward each."""
    from hypergeo.nn import DHGC

    g = torch.Generator().manual_seed(0)
    e = _tree(2665, g)
    x = manifold.expmap0_features(0.3 * torch.randn(2665, 16, generator=g)).requires_grad_()
    layer = DHGC(16, 16, None, manifold)
    graph = layer.graph(x, e)
    h = layer.transform(x).detach().requires_grad_()
    m = layer.aggregate(h, graph).detach().requires_grad_()
    parts = {
        "transform": lambda: layer.transform(x).sum().backward(),
        "aggregate": lambda: layer.aggregate(h, graph).sum().backward(),
        "update": lambda: layer.update(m).sum().backward(),
    }
    return {k: sum(count(f).values()) for k, f in parts.items()}


def main() -> None:
    import hypergeo

    torch.set_num_threads(1)
    print(f"hypergeo from {Path(hypergeo.__file__).parent}")
    print("| manifold | ops per fwd+bwd | mul | one layer: transform / aggregate / update |")
    print("|---|---|---|---|")
    for name, M in (
        ("ball", hypergeo.PoincareBall()),
        ("hyperboloid", hypergeo.Lorentz()),
        ("flat", hypergeo.Euclidean()),
    ):
        ops = count(_given_graph(M))
        s = steps(M)
        split = " / ".join(str(s[k]) for k in ("transform", "aggregate", "update"))
        print(f"| {name} | {sum(ops.values())} | {ops['mul']} | {split} |")


if __name__ == "__main__":
    main()
