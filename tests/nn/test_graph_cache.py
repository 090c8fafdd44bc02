"""``cached=True`` on the given-graph convolutions: the prepared graph is reused only while the
same, unmodified graph tensors come back, and the outputs equal the uncached layer's."""

from __future__ import annotations

import pytest
import torch

import hypergeo
from hypergeo.nn import DHGC, HGCNConv


def _pair(kind: str, manifold):
    torch.manual_seed(0)
    if kind == "dhgc":
        a, b = DHGC(4, 3, None, manifold, cached=True), DHGC(4, 3, None, manifold)
    else:
        a = HGCNConv(4, 3, manifold, aggr="midpoint", cached=True)
        b = HGCNConv(4, 3, manifold, aggr="midpoint")
    b.load_state_dict(a.state_dict())
    return a, b


def _call(layer, x, e, w=None):
    return layer(x, e, edge_weight=w) if isinstance(layer, DHGC) else layer(x, e, w)


@pytest.mark.parametrize("kind", ["dhgc", "hgcn"])
@pytest.mark.parametrize(
    "manifold",
    [hypergeo.PoincareBall(), hypergeo.Lorentz(), hypergeo.Euclidean()],
    ids=["ball", "lorentz", "flat"],
)
def test_cached_graph_is_reused_and_equals_uncached(kind, manifold) -> None:
    cached, plain = _pair(kind, manifold)
    x = manifold.expmap0_features(0.3 * torch.randn(6, 4))
    e = torch.tensor([[0, 1, 2, 3, 4, 5, 1], [1, 2, 3, 4, 5, 0, 0]])
    w = torch.rand(7)
    torch.testing.assert_close(_call(cached, x, e, w), _call(plain, x, e, w))
    first = cached._graph_cache._graph
    assert first is not None
    torch.testing.assert_close(_call(cached, x, e, w), _call(plain, x, e, w))
    assert cached._graph_cache._graph is first  # the same prepared graph
    # an in-place edit of the graph is seen (its version counter), and so is a new tensor
    e[1, 0] = 3
    torch.testing.assert_close(_call(cached, x, e, w), _call(plain, x, e, w))
    assert cached._graph_cache._graph is not first
    second = cached._graph_cache._graph
    e2 = e.clone()
    e2[1, 1] = 5
    torch.testing.assert_close(_call(cached, x, e2, w), _call(plain, x, e2, w))
    assert cached._graph_cache._graph is not second
    # other nodes counts / dtypes are other graphs; reset_parameters forgets it
    x7 = manifold.expmap0_features(0.3 * torch.randn(7, 4))
    torch.testing.assert_close(_call(cached, x7, e2, w), _call(plain, x7, e2, w))
    cached.reset_parameters()
    assert cached._graph_cache._graph is None


def test_learned_edge_weights_are_not_cached() -> None:
    """Weights that require grad get their gradient on every call (no stale graph)."""
    ball = hypergeo.PoincareBall()
    layer = HGCNConv(4, 3, ball, aggr="tangent", cached=True)
    x = ball.expmap0(0.3 * torch.randn(5, 4))
    e = torch.tensor([[0, 1, 2, 3], [1, 2, 3, 4]])
    w = torch.rand(4, requires_grad=True)
    for _ in range(2):
        layer(x, e, w).sum().backward()
    assert w.grad is not None and torch.isfinite(w.grad).all()
    assert layer._graph_cache._graph is None


def test_cached_errors_still_raised() -> None:
    """The checks run when a graph is prepared: a bad edge_index fails on its first call."""
    layer = DHGC(4, 3, None, hypergeo.PoincareBall(), cached=True)
    x = hypergeo.PoincareBall().expmap0(0.3 * torch.randn(5, 4))
    with pytest.raises(ValueError, match="edge_index"):
        layer(x, edge_index=torch.tensor([[0, 1], [1, 9]]))
    assert "cached=True" in repr(layer)


def test_lorentz_conv_cached() -> None:
    """``LorentzConv(cached=True)``: the same outputs and gradients as uncached, one prepared
    graph while the tensors are unchanged, a fresh one after an in-place edit."""
    from hypergeo.nn import LorentzConv

    H = hypergeo.Lorentz()
    torch.manual_seed(0)
    a, b = LorentzConv(4, 3, H, cached=True), LorentzConv(4, 3, H)
    b.load_state_dict(a.state_dict())
    x = H.expmap0_features(0.3 * torch.randn(6, 4))
    e = torch.tensor([[0, 1, 2, 3, 4, 5, 1], [1, 2, 3, 4, 5, 0, 0]])
    w = torch.rand(7)
    for _ in range(2):
        torch.testing.assert_close(a(x, e, w), b(x, e, w))
    first = a._graph_cache._graph
    assert first is not None
    a(x, e, w).sum().backward()
    b(x, e, w).sum().backward()
    for (name, pa), pb in zip(a.named_parameters(), b.parameters(), strict=True):
        torch.testing.assert_close(pa.grad, pb.grad, msg=name)
    assert a._graph_cache._graph is first
    e[0, 0] = 2
    torch.testing.assert_close(a(x, e, w), b(x, e, w))
    assert a._graph_cache._graph is not first
    a.reset_parameters()
    assert a._graph_cache._graph is None
