"""The z-buffer rasteriser against a per-pixel brute-force oracle and analytic cases."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from examples.dhanet.raster import concat_meshes, render, vertex_normals

K = np.array([[100.0, 0.0, 16.0], [0.0, 100.0, 16.0], [0.0, 0.0, 1.0]])


def _oracle(verts: np.ndarray, faces: np.ndarray, K: np.ndarray, h: int, w: int):
    """Nearest face and depth per pixel centre by looping over pixels and faces."""
    uvz = verts @ K.T
    uv = uvz[:, :2] / uvz[:, 2:3]
    depth = np.full((h, w), np.inf)
    fid = np.full((h, w), -1)
    for i in range(h):
        for j in range(w):
            for f, (a, b, c) in enumerate(faces):
                pa, pb, pc = uv[a], uv[b], uv[c]
                area = (pb[0] - pa[0]) * (pc[1] - pa[1]) - (pb[1] - pa[1]) * (pc[0] - pa[0])
                if abs(area) < 1e-12:
                    continue
                p = np.array([j, i], dtype=float)
                w0 = ((pb[0] - p[0]) * (pc[1] - p[1]) - (pb[1] - p[1]) * (pc[0] - p[0])) / area
                w1 = ((pc[0] - p[0]) * (pa[1] - p[1]) - (pc[1] - p[1]) * (pa[0] - p[0])) / area
                w2 = 1 - w0 - w1
                if min(w0, w1, w2) < 0:
                    continue
                z = 1.0 / (w0 / verts[a, 2] + w1 / verts[b, 2] + w2 / verts[c, 2])
                if z < depth[i, j]:
                    depth[i, j], fid[i, j] = z, f
    return depth, fid


def _random_mesh(rng: np.random.Generator, n_faces: int) -> tuple[np.ndarray, np.ndarray]:
    centres = np.stack(
        [
            rng.uniform(-0.15, 0.15, n_faces),
            rng.uniform(-0.15, 0.15, n_faces),
            rng.uniform(0.8, 1.2, n_faces),
        ],
        1,
    )
    verts = (centres[:, None] + rng.normal(0, 0.06, (n_faces, 3, 3))).reshape(-1, 3)
    return verts, np.arange(3 * n_faces).reshape(-1, 3)


class TestRender:
    @pytest.mark.parametrize("seed", [0, 1, 2])
    def test_matches_brute_force_oracle(self, seed: int) -> None:
        rng = np.random.default_rng(seed)
        verts, faces = _random_mesh(rng, 12)
        out = render(verts.astype(np.float32), faces, np.full_like(verts, 0.5), K, (32, 32))
        depth, fid = _oracle(verts, faces, K, 32, 32)
        assert (out.mask == (fid >= 0)).mean() > 0.995  # edge pixels may differ by rounding
        both = out.mask & (fid >= 0)
        np.testing.assert_allclose(out.depth[both], depth[both], rtol=1e-4)
        # Where face ids differ the two faces must be at the same depth (a tie on an edge).
        differ = both & (out.face_id != fid)
        assert differ.mean() < 0.01

    def test_triangle_area_and_plane_depth(self) -> None:
        # A tilted triangle: its covered pixel count is its projected area, and the depth at
        # every pixel is the ray/plane intersection (perspective-correct interpolation).
        v = np.array([[-0.1, -0.1, 1.0], [0.12, -0.08, 1.4], [0.0, 0.12, 1.1]])
        out = render(v, np.array([[0, 1, 2]]), np.ones((3, 3)), K, (32, 32))
        uv = (v @ K.T)[:, :2] / (v @ K.T)[:, 2:]
        e1, e2 = uv[1] - uv[0], uv[2] - uv[0]
        area = 0.5 * abs(e1[0] * e2[1] - e1[1] * e2[0])
        perim = sum(np.linalg.norm(uv[i] - uv[(i + 1) % 3]) for i in range(3))
        assert abs(out.mask.sum() - area) < perim
        n = np.cross(v[1] - v[0], v[2] - v[0])
        ii, jj = np.nonzero(out.mask)
        rays = np.stack([(jj - 16) / 100.0, (ii - 16) / 100.0, np.ones_like(jj, float)], 1)
        t = (v[0] @ n) / (rays @ n)
        np.testing.assert_allclose(out.depth[ii, jj], t, rtol=1e-5)
        assert np.isinf(out.depth[~out.mask]).all() and (out.face_id[~out.mask] == -1).all()

    def test_nearer_face_wins_in_any_order(self) -> None:
        tri = np.array([[-0.2, -0.2, 0.0], [0.2, -0.2, 0.0], [0.0, 0.2, 0.0]])
        near, far = tri + np.array([0, 0, 1.0]), tri + np.array([0.02, 0, 2.0])
        cols = np.ones((6, 3))
        for order, nearest in (((near, far), 0), ((far, near), 1)):
            v = np.concatenate(order)
            out = render(v, np.array([[0, 1, 2], [3, 4, 5]]), cols, K, (32, 32))
            assert (out.face_id[16, 16]) == nearest
            assert out.depth[16, 16] == pytest.approx(1.0, rel=1e-6)

    def test_lambert_and_ambient(self) -> None:
        v = np.array([[-0.5, -0.5, 1.0], [0.5, -0.5, 1.0], [0.0, 0.5, 1.0]])
        col = np.full((3, 3), 0.8)
        lit = render(v, np.array([[0, 1, 2]]), col, K, (32, 32), light_dir=(0, 0, -1), ambient=0.2)
        side = render(v, np.array([[0, 1, 2]]), col, K, (32, 32), light_dir=(1, 0, 0), ambient=0.2)
        assert lit.rgb[16, 16] == pytest.approx([0.8] * 3, abs=1e-5)  # n . l = 1
        assert side.rgb[16, 16] == pytest.approx([0.16] * 3, abs=1e-5)  # ambient only

    def test_background_behind_and_culling(self) -> None:
        bg = np.random.default_rng(0).random((32, 32, 3)).astype(np.float32)
        behind = np.array([[-0.1, -0.1, -1.0], [0.1, -0.1, -1.0], [0.0, 0.1, -1.0]])
        out = render(behind, np.array([[0, 1, 2]]), np.ones((3, 3)), K, (32, 32), background=bg)
        assert not out.mask.any()
        np.testing.assert_array_equal(out.rgb, bg)

    def test_torch_in_torch_out_and_numpy_in_numpy_out(self) -> None:
        rng = np.random.default_rng(3)
        verts, faces = _random_mesh(rng, 5)
        col = rng.random(verts.shape)
        a = render(verts, faces, col, K, (24, 20))
        b = render(
            torch.tensor(verts), torch.tensor(faces), torch.tensor(col), torch.tensor(K), (24, 20)
        )
        assert isinstance(a.rgb, np.ndarray) and isinstance(b.rgb, torch.Tensor)
        assert a.rgb.shape == (24, 20, 3) and a.face_id.dtype == np.int64
        assert a.mask.dtype == bool and a.depth.dtype == np.float32
        np.testing.assert_array_equal(a.face_id, b.face_id.numpy())
        np.testing.assert_allclose(a.rgb, b.rgb.numpy())

    def test_concat_meshes_offsets_faces(self) -> None:
        v1, f1 = np.zeros((3, 3)), np.array([[0, 1, 2]])
        v2, f2 = np.ones((4, 3)), np.array([[0, 1, 2], [1, 2, 3]])
        v, f, c = concat_meshes([(v1, f1, v1), (v2, f2, v2)])
        assert v.shape == (7, 3) and c.shape == (7, 3)
        np.testing.assert_array_equal(f, [[0, 1, 2], [3, 4, 5], [4, 5, 6]])

    def test_vertex_normals_of_a_tetrahedron_point_outwards(self) -> None:
        v = torch.tensor([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
        f = torch.tensor([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
        n = vertex_normals(v, f)
        centroid = v.mean(0)
        assert ((n * (v - centroid)).sum(1) > 0).all()
        torch.testing.assert_close(n.norm(dim=1), torch.ones(4))

    @pytest.mark.parametrize(
        ("kwargs", "match"),
        [
            ({"verts_cam": np.zeros((3, 2))}, "verts_cam: expected shape"),
            ({"faces": np.array([[0, 1, 5]])}, "faces: expected indices"),
            ({"vertex_colors": np.zeros((2, 3))}, "vertex_colors: expected shape"),
            ({"K": np.eye(2)}, "K: expected shape"),
            ({"image_size": (0, 4)}, "image_size"),
            ({"ambient": 1.5}, "ambient"),
            ({"verts_cam": np.array([[np.nan, 0, 1], [0, 0, 1], [1, 0, 1]])}, "NaN"),
            ({"background": np.zeros((4, 4, 3))}, "background: expected shape"),
        ],
    )
    def test_invalid_input_raises(self, kwargs: dict, match: str) -> None:
        args = {
            "verts_cam": np.array([[0.0, 0, 1], [0.1, 0, 1], [0, 0.1, 1]]),
            "faces": np.array([[0, 1, 2]]),
            "vertex_colors": np.ones((3, 3)),
            "K": K,
            "image_size": (8, 8),
        }
        args.update(kwargs)
        with pytest.raises(ValueError, match=match):
            render(**args)
