"""HandLayer: MANO semantics (LBS, kinematic tree, PCA, joint order), against a naive oracle."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from examples.dhanet.hand import MANO_TO_MANOPTH, HandLayer, load_bundled_hand
from examples.dhanet.hand.rotations import axis_angle_to_matrix, pose_feature

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def assets():
    return load_bundled_hand("right")


def _descendants(parents: np.ndarray, j: int) -> set[int]:
    out = {j}
    for k in range(len(parents)):
        p = k
        while p != -1:
            if p == j:
                out.add(k)
                break
            p = parents[p]
    return out


def _naive_lbs(a, full_pose: np.ndarray, betas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Loop-based LBS in float64 for one hand (metres, uncentred, MANO joint order)."""
    v_shaped = a.v_template + a.shapedirs @ betas
    J = a.J_regressor @ v_shaped
    R = Rotation.from_rotvec(full_pose.reshape(16, 3)).as_matrix()
    feat = np.concatenate([(R[j] - np.eye(3)).ravel() for j in range(1, 16)])
    v_posed = v_shaped + a.posedirs @ feat
    G = [None] * 16
    for j in range(16):
        T = np.eye(4)
        T[:3, :3] = R[j]
        p = a.kintree_parents[j]
        T[:3, 3] = J[j] - (J[p] if p >= 0 else 0)
        G[j] = T if p < 0 else G[p] @ T
    verts = np.zeros_like(v_posed)
    for v in range(len(v_posed)):
        M = sum(a.weights[v, j] * (G[j] @ np.block([[np.eye(3), -J[j][:, None]], [0, 0, 0, 1]]))
                for j in range(16))  # fmt: skip
        verts[v] = (M @ np.append(v_posed[v], 1.0))[:3]
    joints = np.array([G[j][:3, 3] for j in range(16)])
    return verts, joints


class TestRotations:
    def test_matches_scipy_and_is_rotation(self):
        w = torch.randn(64, 3, dtype=torch.float64) * 2
        w[0] = 0.0
        w[1] = torch.tensor([1e-9, -2e-9, 0.0])
        R = axis_angle_to_matrix(w)
        ref = Rotation.from_rotvec(w.numpy()).as_matrix()
        np.testing.assert_allclose(R.numpy(), ref, atol=1e-12)
        eye = torch.eye(3, dtype=torch.float64).expand(64, 3, 3)
        torch.testing.assert_close(R @ R.transpose(-1, -2), eye, atol=1e-12, rtol=0)

    def test_gradcheck_including_zero(self):
        w = torch.randn(4, 3, dtype=torch.float64)
        w[0] = 0.0
        w[1] = 1e-5
        w.requires_grad_(True)
        assert torch.autograd.gradcheck(axis_angle_to_matrix, (w,))

    def test_pose_feature_layout(self):
        R = axis_angle_to_matrix(torch.randn(2, 16, 3))
        f = pose_feature(R)
        assert f.shape == (2, 135)
        torch.testing.assert_close(f[:, :9], (R[:, 1] - torch.eye(3)).reshape(2, 9))

    def test_errors(self):
        with pytest.raises(ValueError, match="w: expected"):
            axis_angle_to_matrix(torch.zeros(2, 4))
        with pytest.raises(ValueError, match="rotations: expected"):
            pose_feature(torch.zeros(2, 3, 3))


class TestHandLayer:
    def test_zero_pose_returns_template(self, assets):
        layer = HandLayer(assets, center_idx=None)
        out = layer(torch.zeros(3, 33), torch.zeros(3, 10))
        expected = torch.as_tensor(assets.v_template, dtype=torch.float32) * 1000
        torch.testing.assert_close(out.verts, expected.expand(3, -1, -1), atol=1e-4, rtol=0)
        J = assets.J_regressor @ assets.v_template * 1000
        tips = assets.v_template[assets.fingertip_ids] * 1000
        full = np.concatenate([J, tips])[list(MANO_TO_MANOPTH)]
        np.testing.assert_allclose(out.joints[0].numpy(), full, atol=1e-3)

    def test_centring_and_translation(self, assets):
        layer = HandLayer(assets)  # center_idx=0: the wrist
        pose = torch.randn(2, 33) * 0.5
        betas = torch.randn(2, 10)
        centred = layer(pose, betas)
        assert centred.joints[:, 0].abs().max() < 1e-4
        raw = HandLayer(assets, center_idx=None)(pose, betas)
        trans = torch.tensor([[0.1, -0.2, 0.5], [0.0, 0.0, 0.3]])
        moved = layer(pose, betas, trans)
        torch.testing.assert_close(
            moved.verts, raw.verts + 1000 * trans[:, None], atol=1e-3, rtol=0
        )
        torch.testing.assert_close(centred.verts, raw.verts - raw.joints[:, :1], atol=1e-3, rtol=0)

    @pytest.mark.parametrize("joint", [0, 1, 4, 8, 11, 13, 14])
    def test_rotating_a_joint_moves_only_its_descendants(self, assets, joint):
        layer = HandLayer(assets, use_pca=False, center_idx=None)
        pose = torch.zeros(1, 48)
        betas = torch.randn(1, 10) * 0.5
        rest = layer(pose, betas)
        pose[0, 3 * joint : 3 * joint + 3] = torch.tensor([0.4, -0.7, 0.5])
        moved = layer(pose, betas)
        desc = _descendants(assets.kintree_parents, joint)
        tip_of = {15: 16, 3: 17, 6: 18, 12: 19, 9: 20}  # distal MANO joint -> its tip (16..20)
        order = list(MANO_TO_MANOPTH)
        for row, mano in enumerate(order):
            skeleton = mano if mano < 16 else next(k for k, v in tip_of.items() if v == mano)
            delta = (moved.joints[0, row] - rest.joints[0, row]).norm()
            if mano < 16 and (mano == joint or mano not in desc):
                assert delta < 1e-3, (row, mano)  # the joint itself rotates in place
            elif skeleton in desc:
                assert delta > 1.0, (row, mano)
        w_sub = assets.weights[:, sorted(desc)].sum(1)
        still = torch.as_tensor(w_sub < 1e-9)
        moved_v = (moved.verts[0] - rest.verts[0]).norm(dim=-1)
        if still.any():  # rotating the root moves everything
            assert moved_v[still].max() < 1e-3
        assert moved_v[~still].max() > 1.0

    def test_pca_equals_full_axis_angle(self, assets):
        pca = HandLayer(assets, ncomps=12)
        full = HandLayer(assets, use_pca=False)
        coeffs = torch.randn(4, 15)
        full_pose = pca.full_pose(coeffs)
        expected = torch.cat([coeffs[:, :3], coeffs[:, 3:] @ pca.hands_components], 1)
        torch.testing.assert_close(full_pose, expected)
        betas = torch.randn(4, 10)
        a, b = pca(coeffs, betas), full(full_pose, betas)
        torch.testing.assert_close(a.verts, b.verts, atol=1e-3, rtol=0)

    def test_flat_hand_mean_false_uses_mean(self, assets):
        layer = HandLayer(assets, ncomps=6, flat_hand_mean=False)
        fp = layer.full_pose(torch.zeros(1, 9))
        np.testing.assert_allclose(fp[0, 3:].numpy(), assets.hands_mean, atol=1e-6)

    def test_against_naive_lbs_with_pose_blend_shapes(self, assets):
        rng = np.random.default_rng(3)
        a = replace(assets, posedirs=rng.normal(0, 1e-3, assets.posedirs.shape))
        layer = HandLayer(a, use_pca=False, center_idx=None).double()
        pose = torch.tensor(rng.normal(0, 0.4, (2, 48)))
        betas = torch.tensor(rng.normal(0, 1.0, (2, 10)))
        out = layer(pose, betas)
        for b in range(2):
            verts, joints = _naive_lbs(a, pose[b].numpy(), betas[b].numpy())
            np.testing.assert_allclose(out.verts[b].numpy(), verts * 1000, atol=1e-5)
            tips = verts[a.fingertip_ids]
            ref = np.concatenate([joints, tips])[list(MANO_TO_MANOPTH)] * 1000
            np.testing.assert_allclose(out.joints[b].numpy(), ref, atol=1e-5)  # float32 buffers

    def test_manopth_joint_order(self, assets):
        out = HandLayer(assets, center_idx=None)(torch.zeros(1, 33), torch.zeros(1, 10))
        tips = torch.as_tensor(assets.v_template[assets.fingertip_ids], dtype=torch.float32) * 1000
        torch.testing.assert_close(out.joints[0, [4, 8, 12, 16, 20]], tips, atol=1e-4, rtol=0)
        j = out.joints[0]
        wrist = j[0]
        for finger in range(5):  # base to tip: distance from the wrist grows along each finger
            d = (j[1 + 4 * finger : 5 + 4 * finger] - wrist).norm(dim=-1)
            assert (d[1:] > d[:-1]).all(), finger
        # thumb on the radial side (-z for the right hand), little finger on the ulnar side
        assert j[4, 2] < j[8, 2] < j[12, 2] < j[16, 2] < j[20, 2]

    def test_left_hand_is_the_mirror_image(self):
        right = HandLayer(load_bundled_hand("right"), use_pca=False)
        left = HandLayer(load_bundled_hand("left"), use_pca=False)
        pose = torch.randn(3, 48) * 0.4
        betas = torch.randn(3, 10)
        mirrored = pose.reshape(3, 16, 3) * torch.tensor([1.0, -1.0, -1.0])
        r = right(pose, betas)
        lft = left(mirrored.reshape(3, 48), betas)
        m = torch.tensor([-1.0, 1.0, 1.0])
        torch.testing.assert_close(lft.verts, r.verts * m, atol=1e-3, rtol=0)
        torch.testing.assert_close(lft.joints, r.joints * m, atol=1e-3, rtol=0)
        # PCA coefficients mean the same grasp for both hands
        rp, lp = HandLayer(load_bundled_hand("right")), HandLayer(load_bundled_hand("left"))
        c = torch.randn(2, 33)
        c_left = c.clone()
        c_left[:, 1:3] *= -1  # global rotation mirrored
        torch.testing.assert_close(lp(c_left, betas[:2]).verts, rp(c, betas[:2]).verts * m,
                                   atol=1e-3, rtol=0)  # fmt: skip

    def test_gradients_finite_and_dtype(self, assets):
        layer = HandLayer(assets).double()
        pose = torch.zeros(2, 33, dtype=torch.float64, requires_grad=True)
        betas = torch.zeros(2, 10, dtype=torch.float64, requires_grad=True)
        out = layer(pose, betas)
        assert out.verts.dtype == torch.float64
        (out.verts.square().sum() + out.joints.sum()).backward()
        assert torch.isfinite(pose.grad).all() and pose.grad.abs().sum() > 0
        assert torch.isfinite(betas.grad).all() and betas.grad.abs().sum() > 0

    def test_gradcheck(self, assets):
        layer = HandLayer(assets, ncomps=6).double()
        pose = (torch.randn(1, 9, dtype=torch.float64) * 0.5).requires_grad_(True)
        betas = torch.randn(1, 10, dtype=torch.float64).requires_grad_(True)

        def f(p: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
            out = layer(p, b)
            return torch.cat([out.verts[:, ::37].reshape(-1), out.joints.reshape(-1)])

        assert torch.autograd.gradcheck(f, (pose, betas), atol=1e-5)

    def test_buffers_repr_and_num_verts(self, assets):
        layer = HandLayer(assets)
        assert layer.num_verts == 778
        assert layer.faces.dtype == torch.long and layer.faces.shape == (1552, 3)
        assert "ncomps=30" in repr(layer)

    def test_errors(self, assets):
        layer = HandLayer(assets)
        with pytest.raises(ValueError, match=r"pose: expected shape \(B, 33\)"):
            layer(torch.zeros(2, 48), torch.zeros(2, 10))
        with pytest.raises(ValueError, match="betas"):
            layer(torch.zeros(2, 33), torch.zeros(2, 11))
        with pytest.raises(ValueError, match="trans"):
            layer(torch.zeros(2, 33), torch.zeros(2, 10), torch.zeros(2, 2))
        with pytest.raises(ValueError, match="ncomps"):
            HandLayer(assets, ncomps=46)
        with pytest.raises(ValueError, match="center_idx"):
            HandLayer(assets, center_idx=21)
