"""How many query rows the certified kNN search sends to its exhaustive fallback.

Run: ``python benchmarks/knn_fallback_rows.py``. For clouds of 8 x 778 float32 points within a
geodesic spread of one point at radius ``s r`` on the hyperboloid (and the same clouds on the
ball, converted), it counts the rows that the matrix-product certificate leaves to the
exhaustive search (``hypergeo.graph.search.exhaustive``) in ``knn_indices(x, 16)``, and checks
the neighbours against a float64 brute force. Rows sent there are exact but cost a full row
of exact scores each: a search whose certificate fails on most rows is many times slower.
"""

from __future__ import annotations

import torch

import hypergeo
import hypergeo.graph.search as search_module

CLOUDS = [(0.0, 1e-3), (5.0, 1e-3), (10.0, 1e-2), (3.0, 3.0)]  # (s r of the centre, spread)
B, N, K = 8, 778, 16


def cloud(gen: torch.Generator, rho: float, spread: float, dim: int) -> torch.Tensor:
    H = hypergeo.Lorentz()
    base = torch.randn(dim, generator=gen, dtype=torch.float64)
    centre = H.expmap0_features(rho * base / base.norm()).expand(B, N, dim + 1)
    v = spread * torch.randn(B, N, dim + 1, generator=gen, dtype=torch.float64)
    v[..., 0] = 0
    return hypergeo.lorentz.project(H.expmap(centre, H.transp0(centre, v)).float(), c=1.0)


def main() -> None:
    rows: list[int] = []
    original = search_module.exhaustive

    def counting(ops, b, *args):
        rows.append(b.numel())
        return original(ops, b, *args)

    search_module.exhaustive = counting
    H, ball = hypergeo.Lorentz(), hypergeo.PoincareBall()
    print(f"| cloud | D | rows to the exhaustive search, Lorentz / ball (of {B * N}) |")
    print("|---|---|---|")
    for rho, spread in CLOUDS:
        for dim in (3, 64):
            x = cloud(torch.Generator().manual_seed(int(rho) + dim), rho, spread, dim)
            counts = []
            for M, pts in ((H, x), (ball, H.to_ball(x))):
                rows.clear()
                idx = hypergeo.knn_indices(pts, K, manifold=M)
                counts.append(sum(rows))
                d = M.dist(pts.double()[:, :, None], pts.double()[:, None])
                ref = d.topk(K, dim=-1, largest=False).values[..., -1:]
                # exact up to the float32 resolution at the cloud's largest radius
                r_max = torch.asinh(x[..., 1:].double().norm(dim=-1)).max()
                tol = 1e-5 * ref + 8 * torch.finfo(torch.float32).eps * torch.cosh(r_max)
                assert bool((d.gather(-1, idx) <= ref + tol).all()), (rho, spread, dim, M)
            print(f"| spread {spread:g} at s r = {rho:g} | {dim} | {counts[0]} / {counts[1]} |")
    search_module.exhaustive = original


if __name__ == "__main__":
    main()
