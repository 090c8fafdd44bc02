"""DHANet metrics: analytic answers, trimesh as an independent oracle, warnings and errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import trimesh

from examples.dhanet.geometry import (
    MeshWarning,
    close_holes,
    closest_point_on_mesh,
    is_watertight,
    voxelize_solid,
    winding_number,
)
from examples.dhanet.hand import HandLayer, load_bundled_hand
from examples.dhanet.icosphere import icosphere
from examples.dhanet.metrics import (
    chamfer_distance,
    intersection_volume,
    max_penetration_depth,
    mean_joint_error,
    mean_vertex_error,
)


def _sphere(level: int, radius: float, centre=(0.0, 0.0, 0.0), dtype=torch.float64):
    v, f = icosphere(level)
    return torch.as_tensor(v, dtype=dtype) * radius + torch.tensor(
        centre, dtype=dtype
    ), torch.as_tensor(f)


def _cube(half: float = 1.0):
    m = trimesh.creation.box(extents=(2 * half,) * 3)
    return torch.as_tensor(m.vertices), torch.as_tensor(m.faces, dtype=torch.int64)


class _AllTriangles:
    """Stand-in for trimesh's rtree index (not installed): every triangle is a candidate, so
    trimesh's own ray-triangle and containment code runs unchanged, by brute force."""

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        self.bounds = np.concatenate(mesh.bounds)
        self.n = len(mesh.faces)

    def intersection(self, bounds):
        return range(self.n)


def _trimesh(verts: torch.Tensor, faces: torch.Tensor) -> trimesh.Trimesh:
    m = trimesh.Trimesh(verts.double().numpy(), faces.numpy(), process=False)
    m._cache["triangles_tree"] = _AllTriangles(m)
    return m


def _trimesh_distance(m: trimesh.Trimesh, pts: np.ndarray) -> np.ndarray:
    F = len(m.faces)
    tris = np.repeat(m.triangles[None], len(pts), 0).reshape(-1, 3, 3)
    q = trimesh.triangles.closest_point(tris, np.repeat(pts, F, 0))
    return np.linalg.norm(q - np.repeat(pts, F, 0), axis=1).reshape(len(pts), F).min(1)


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def posed_hands():
    torch.manual_seed(7)
    layer = HandLayer(load_bundled_hand()).double()
    pose = torch.randn(3, 33, dtype=torch.float64) * 0.35
    out = layer(pose, torch.randn(3, 10, dtype=torch.float64))
    return out.verts, layer.faces


class TestSimpleMetrics:
    def test_joint_error_root_relative(self):
        gt = torch.randn(4, 21, 3) * 30
        shift = torch.randn(4, 1, 3) * 100
        assert mean_joint_error(gt + shift, gt).abs().max() < 1e-4  # translation removed
        pred = gt.clone()
        pred[:, 1:] += torch.tensor([3.0, 4.0, 0.0])  # every non-root joint off by 5 mm
        torch.testing.assert_close(mean_joint_error(pred, gt), torch.full((4,), 5.0 * 20 / 21))

    def test_vertex_error(self):
        gt = torch.randn(2, 778, 3)
        torch.testing.assert_close(mean_vertex_error(gt + torch.tensor([0, 0, 2.0]), gt),
                                   torch.full((2,), 2.0))  # fmt: skip

    def test_chamfer_identical_is_zero_and_known_shift(self):
        pts = torch.randn(3, 600, 3) * 50
        assert (chamfer_distance(pts, pts) == 0).all()
        grid = torch.stack(torch.meshgrid(*[torch.arange(5.0) * 10] * 3, indexing="ij"), -1)
        grid = grid.reshape(1, -1, 3)
        t = torch.tensor([1.0, 2.0, 2.0])  # |t| = 3, much less than half the spacing
        torch.testing.assert_close(chamfer_distance(grid + t, grid), torch.tensor([18.0]))
        a, b = torch.randn(2, 64, 3), torch.randn(2, 50, 3)
        ref = torch.cdist(a.double(), b.double()) ** 2
        expected = ref.amin(2).mean(1) + ref.amin(1).mean(1)
        torch.testing.assert_close(chamfer_distance(a, b).double(), expected, rtol=1e-5, atol=1e-5)


class TestPenetrationDepth:
    def test_cube_known_depth(self):
        v, f = _cube(10.0)  # 20 mm cube
        hand = torch.tensor([[[3.0, 0, 0], [0, 8.5, 0], [30, 0, 0], [-9.0, -9.0, 2.0]]],
                            dtype=torch.float64)  # fmt: skip
        # depths: 7, 1.5, outside, 1.0 -> max 7
        torch.testing.assert_close(
            max_penetration_depth(hand, v[None], f), torch.tensor([7.0], dtype=torch.float64)
        )
        assert max_penetration_depth(hand[:, 2:3], v[None], f).item() == 0.0

    def test_two_spheres(self):
        R, d = 30.0, 45.0
        a, f = _sphere(3, R)
        b, _ = _sphere(3, R, (d, 0.0, 0.0))
        depth = max_penetration_depth(a[None], b[None], f).item()
        assert abs(depth - (2 * R - d)) < 0.3  # the vertex of A deepest in B, up to facets

    def test_batched_faces_equal_shared(self, posed_hands):
        verts = posed_hands[0][:2]
        ov, of = _sphere(2, 25.0, (40.0, -30.0, 0.0), torch.float64)
        obj = ov[None].expand(2, -1, -1)
        shared = max_penetration_depth(verts, obj, of)
        batched = max_penetration_depth(verts, obj, of[None].expand(2, -1, -1).clone())
        assert (shared > 0).all()
        torch.testing.assert_close(shared, batched)
        padded = torch.cat([of, torch.zeros(7, 3, dtype=torch.int64)])  # (0, 0, 0) padding faces
        torch.testing.assert_close(max_penetration_depth(verts, obj, padded), shared)


class TestIntersectionVolume:
    def test_lens_volume_at_fine_voxels(self):
        R, d = 20.0, 26.0
        a, f = _sphere(4, R)
        b, _ = _sphere(4, R, (d, 0.0, 0.0))
        h = R - d / 2
        lens = 2 * math.pi * h * h * (3 * R - h) / 3 / 1000  # cm^3
        vol = intersection_volume(a[None], f, b[None], f, voxel_size_mm=1.0).item()
        assert abs(vol - lens) / lens < 0.05
        coarse = intersection_volume(a[None], f, b[None], f).item()  # 5 mm, the metric's default
        assert abs(coarse - lens) / lens < 0.3

    def test_surface_variant_under_counts_deep_overlap(self):
        hand, fh = _sphere(3, 30.0)
        obj, fo = _sphere(3, 12.0, (5.0, 0.0, 0.0))  # the object lies wholly inside the hand
        kw = {"voxel_size_mm": 2.0}
        solid = intersection_volume(hand[None], fh, obj[None], fo, **kw).item()
        surface = intersection_volume(hand[None], fh, obj[None], fo, mode="surface", **kw).item()
        obj_vol = 4 / 3 * math.pi * 12**3 / 1000
        assert abs(solid - obj_vol) / obj_vol < 0.05
        assert 0.2 * solid < surface < 0.8 * solid  # only a shell of surface voxels counts

    def test_disjoint_and_contained(self):
        a, f = _sphere(3, 10.0)
        far, _ = _sphere(3, 10.0, (50.0, 0.0, 0.0))
        assert intersection_volume(a[None], f, far[None], f).item() == 0.0
        small, _ = _sphere(3, 5.0)
        inner = intersection_volume(a[None], f, small[None], f, voxel_size_mm=0.5).item()
        sphere_vol = 4 / 3 * math.pi * 125 / 1000
        assert abs(inner - sphere_vol) / sphere_vol < 0.05

    def test_solid_voxels_agree_with_winding_numbers(self, posed_hands):
        verts, faces = posed_hands
        v = verts[0]
        origin = v.amin(0) + 0.37
        shape = tuple(int(n) for n in ((v.amax(0) - origin) / 12.0).ceil())
        grid = voxelize_solid(v, faces, origin, 12.0, shape)
        idx = torch.stack(torch.meshgrid(*[torch.arange(n) for n in shape], indexing="ij"), -1)
        centres = origin + 12.0 * idx.reshape(-1, 3).double()
        inside = winding_number(centres, v, faces) > 0.5
        assert (grid.reshape(-1) == inside).float().mean() > 0.995  # boundary ties at most
        assert inside.any()


class TestAgainstTrimesh:
    def test_containment_and_distance_hand_vertices_in_objects(self, posed_hands):
        verts, _ = posed_hands
        rng = np.random.default_rng(0)
        for b in range(3):
            ov, of = _sphere(2, 30.0, (40.0, -25.0, 5.0))
            ov = ov * torch.tensor(rng.uniform(0.7, 1.3, 3))  # an ellipsoid
            m = _trimesh(ov, of)
            pts = verts[b]
            ours = (winding_number(pts, ov, of) > 0.5).numpy()
            np.testing.assert_array_equal(ours, m.contains(pts.numpy()))
            sel = rng.choice(len(pts), 60, replace=False)
            d, _ = closest_point_on_mesh(pts[sel], ov, of)
            np.testing.assert_allclose(d.numpy(), _trimesh_distance(m, pts[sel].numpy()), atol=1e-6)

    def test_containment_and_distance_in_posed_hands(self, posed_hands):
        verts, faces = posed_hands
        rng = np.random.default_rng(1)
        for b in range(3):
            v = verts[b]
            m = _trimesh(v, faces)
            lo, hi = v.amin(0).numpy(), v.amax(0).numpy()
            pts = rng.uniform(lo, hi, (150, 3))
            pts = np.concatenate([pts, v.numpy()[::20] + rng.normal(0, 2.0, (39, 3))])
            w = winding_number(torch.as_tensor(pts), v, faces).numpy()
            ours, theirs = w > 0.5, m.contains(pts)
            overlap = w > 1.5  # inside two self-intersecting parts: parity says "outside"
            np.testing.assert_array_equal(ours[~overlap], theirs[~overlap])
            assert overlap.mean() < 0.05 and ours.any()
            assert np.abs(w - np.round(w)).max() < 1e-6  # a closed mesh: integer winding
            d, cp = closest_point_on_mesh(torch.as_tensor(pts[:80]), v, faces)
            np.testing.assert_allclose(d.numpy(), _trimesh_distance(m, pts[:80]), atol=1e-6)
            # the returned point lies on the mesh at the returned distance
            np.testing.assert_allclose((cp - torch.as_tensor(pts[:80])).norm(dim=1), d, atol=1e-9)


class TestWatertightness:
    def test_open_object_warns(self, posed_hands):
        verts, _ = posed_hands
        ov, of = _sphere(2, 30.0, (40.0, -25.0, 5.0))
        holey = of[1:]
        with pytest.warns(MeshWarning, match="obj_faces: mesh is not watertight"):
            max_penetration_depth(verts[:1], ov[None], holey)

    def test_flipped_face_warns_approximate(self, posed_hands):
        verts, _ = posed_hands
        ov, of = _sphere(2, 30.0, (40.0, -25.0, 5.0))
        flipped = of.clone()
        flipped[0] = flipped[0].flip(0)
        assert not is_watertight(flipped)
        with pytest.warns(MeshWarning, match="inconsistently oriented.*approximate"):
            max_penetration_depth(verts[:1], ov[None], flipped)

    def test_open_wrist_is_closed_with_a_warning(self, posed_hands):
        verts, faces = posed_hands
        ov, of = _sphere(3, 30.0, (40.0, -25.0, 5.0))
        ref = intersection_volume(verts[:1], faces, ov[None], of)
        cap = torch.nonzero(torch.as_tensor(load_bundled_hand().v_template[:, 0] <= 0)).squeeze(1)
        keep = ~torch.isin(faces, cap).all(1)  # drop the wrist cap: an open hand like MANO
        open_faces = faces[keep]
        assert not is_watertight(open_faces) and is_watertight(close_holes(open_faces))
        with pytest.warns(MeshWarning, match="hand_faces.*closed by fan triangulation"):
            vol = intersection_volume(verts[:1], open_faces, ov[None], of)
        assert vol.item() == ref.item() > 0


class TestThreads:
    def test_setting_restored_and_results_equal(self, posed_hands, monkeypatch):
        import examples.dhanet.metrics as metrics

        verts, faces = posed_hands
        ov, of = _sphere(2, 30.0, (40.0, -25.0, 5.0))
        obj = ov[None].expand(3, -1, -1)
        torch.set_num_threads(2)
        try:
            a = max_penetration_depth(verts, obj, of), intersection_volume(verts, faces, obj, of)
            assert torch.get_num_threads() == 2  # restored after the call
            monkeypatch.setattr(metrics, "METRIC_THREADS", None)
            b = max_penetration_depth(verts, obj, of), intersection_volume(verts, faces, obj, of)
        finally:
            torch.set_num_threads(1)
        torch.testing.assert_close(a, b)
        assert (a[0] > 0).any() and (a[1] > 0).any()


class TestErrors:
    def test_shapes_and_values(self):
        v, f = _sphere(1, 10.0)
        x = torch.zeros(2, 21, 3)
        with pytest.raises(ValueError, match=r"pred: expected shape \(B, 21, 3\)"):
            mean_joint_error(torch.zeros(2, 20, 3), x)
        with pytest.raises(ValueError, match="gt: expected batch size 2"):
            mean_joint_error(x, torch.zeros(3, 21, 3))
        with pytest.raises(ValueError, match="gt_points: expected finite"):
            chamfer_distance(torch.zeros(1, 5, 3), torch.full((1, 5, 3), float("nan")))
        with pytest.raises(ValueError, match="obj_faces: expected indices"):
            max_penetration_depth(v[None], v[None], f + 1000)
        with pytest.raises(ValueError, match="mode: expected 'solid' or 'surface'"):
            intersection_volume(v[None], f, v[None], f, mode="volume")
        with pytest.raises(ValueError, match="voxel_size_mm: expected a positive"):
            intersection_volume(v[None], f, v[None], f, voxel_size_mm=0)
        with pytest.raises(ValueError, match="obj_faces: expected shape"):
            max_penetration_depth(v[None], v[None], f[None].expand(2, -1, -1))
