"""Hand-object data sets that all yield one sample dict: ObMan (and the synthetic set written in
its format), HO-3D v2 and FHB-, plus augmentations and a padding collate function.

Sample dict (one per ``__getitem__``; mm, root-relative, OpenCV camera axes):
``image (3, H, W)`` float32 ``pixels / 255 - 0.5``; ``hand_verts3d (778, 3)``;
``hand_joints3d (21, 3)`` (manopth order: wrist, thumb..pinky base to tip);
``hand_joints2d (21, 2)`` pixels; ``hand_betas (10,)``; ``hand_pose (3 + ncomps,)``;
``obj_verts3d (V, 3)``; ``obj_faces (F, 3)`` int64; ``obj_points3d (600, 3)``;
``root_joint_cam (3,)`` (wrist, camera frame, mm); ``K (3, 3)``; ``side``; ``sample_id``;
``dataset``; flags ``has_hand_pose``, ``has_hand_betas``, ``has_hand_verts``,
``has_hand_joints3d``, ``has_obj_verts``.
"""

from examples.dhanet.data.collate import collate
from examples.dhanet.data.fhb import FHBDataset
from examples.dhanet.data.ho3d import HO3DDataset
from examples.dhanet.data.obman import ObManDataset, SyntheticDataset
from examples.dhanet.data.transforms import AugmentConfig

__all__ = [
    "AugmentConfig",
    "FHBDataset",
    "HO3DDataset",
    "ObManDataset",
    "SyntheticDataset",
    "collate",
]
