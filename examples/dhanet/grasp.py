"""Placing a hand around an object: palm contact, then fingers closing until they touch.

All in the hand's flat, wrist-centred frame (mm). The palm frame comes from the flat hand's
joints (manopth order): finger direction ``d = normalize(J_middle_mcp - J_wrist)``, thumb side
``t = normalize(J_index_mcp - J_pinky_mcp)`` (orthogonalised), palm normal ``n = t x d`` for a
right hand (``d x t`` for a left one). A finger bone with direction ``b`` flexes about
``normalize(b x n)`` (its tip then moves towards ``n``); the thumb flexes towards
``n - 0.5 t`` (across the palm).

Grasp: (1) the object, oriented with its main axis across the palm for elongated shapes, is
pushed along ``-n`` onto the palm until its signed distance to the hand is ``gap``;
(2) every finger closes (MCP, PIP, DIP angles scaled together by ``s in [0, 1]``) until its
vertices first reach the object (a grid search batched over ``s``, then bisection);
(3) the two distal joints keep closing alone until they touch too (finger wraps).
Contact is declared at signed distance ``-contact_mm`` (a slight squeeze of the soft skin).
The penetration of the result is measured, not assumed: :class:`Grasp` reports it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from examples.dhanet.data.transforms import axis_angle_matrix
from examples.dhanet.hand import HandLayer
from examples.dhanet.shapes import Shape

__all__ = ["FINGER_JOINTS", "Grasp", "HandFrame", "grasp_object", "hand_frame"]

#: MANO joint indices (16-joint skeleton order: wrist, index 1-3, middle, pinky, ring, thumb).
FINGER_JOINTS: dict[str, tuple[int, int, int]] = {
    "index": (1, 2, 3),
    "middle": (4, 5, 6),
    "pinky": (7, 8, 9),
    "ring": (10, 11, 12),
    "thumb": (13, 14, 15),
}
#: manopth 21-joint indices (base..tip) of each finger, for bone directions.
_MANOPTH_CHAIN: dict[str, tuple[int, int, int, int]] = {
    "thumb": (1, 2, 3, 4),
    "index": (5, 6, 7, 8),
    "middle": (9, 10, 11, 12),
    "ring": (13, 14, 15, 16),
    "pinky": (17, 18, 19, 20),
}
#: Maximum flexion (radians) of the three joints of each finger at ``s = 1``.
_MAX_FLEX = {"thumb": (0.9, 0.7, 1.0)}
_DEFAULT_FLEX = (1.45, 1.7, 1.2)


@dataclass
class HandFrame:
    """Palm frame of the flat hand: ``d`` fingers, ``t`` thumb side, ``n`` palm normal (unit
    ``(3,)``), ``palm (3,)`` palm centre (mm), and per-finger flexion axes ``axes[f] (3, 3)``."""

    d: np.ndarray
    t: np.ndarray
    n: np.ndarray
    palm: np.ndarray
    axes: dict[str, np.ndarray]


@dataclass
class Grasp:
    """A grasp: ``pose (48,)`` (global zero + 45 joint axis-angles, flat mean), the object
    pose in the flat hand frame (``R (3, 3)``, ``center (3,)`` mm, so a model vertex ``v`` (m)
    sits at ``R v * 1000 + center``), per-finger closure, and the hand's measured
    ``penetration_mm`` (max depth of a hand vertex inside the object) and ``contact_fingers``
    (fingers that reached the object)."""

    pose: np.ndarray
    R: np.ndarray
    center: np.ndarray
    closure: dict[str, float]
    penetration_mm: float
    contact_fingers: int
    verts: np.ndarray
    joints: np.ndarray


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-12)


def hand_frame(joints: np.ndarray, side: str = "right") -> HandFrame:
    """Palm frame and flexion axes from the flat hand's ``joints (21, 3)`` (manopth order)."""
    d = _unit(joints[9] - joints[0])
    t = joints[5] - joints[17]
    t = _unit(t - d * (t @ d))
    n = np.cross(t, d) if side == "right" else np.cross(d, t)
    palm = 0.45 * joints[0] + 0.55 * joints[[5, 9, 13, 17]].mean(axis=0)
    axes = {}
    for finger, chain in _MANOPTH_CHAIN.items():
        target = _unit(n - 0.5 * t) if finger == "thumb" else n
        rows = []
        for k in range(3):
            b = _unit(joints[chain[k + 1]] - joints[chain[k]])
            a = np.cross(b, target)
            if np.linalg.norm(a) < 1e-6:
                a = np.cross(b, t)
            rows.append(_unit(a))
        axes[finger] = np.stack(rows)
    return HandFrame(d=d, t=t, n=n, palm=palm, axes=axes)


def _finger_vertex_sets(weights: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per finger: vertices dominated by its three joints, and by its two distal joints."""
    dom = weights.argmax(axis=1)
    out = {}
    for finger, (j1, j2, j3) in FINGER_JOINTS.items():
        out[finger] = (
            np.nonzero(np.isin(dom, (j1, j2, j3)))[0],
            np.nonzero(np.isin(dom, (j2, j3)))[0],
        )
    return out


def _poses(
    frame: HandFrame,
    prox: dict[str, np.ndarray],
    dist: dict[str, np.ndarray],
    spread: dict[str, np.ndarray],
) -> np.ndarray:
    """Batch of full poses ``(B, 48)`` from per-finger closures ``prox[f], dist[f] (B,)``:
    joint k of finger f rotates by ``(prox + [0, dist, dist][k]) * max_flex[f][k]``."""
    B = len(next(iter(prox.values())))
    pose = np.zeros((B, 16, 3))
    for finger, joints in FINGER_JOINTS.items():
        flex = _MAX_FLEX.get(finger, _DEFAULT_FLEX)
        for k, j in enumerate(joints):
            s = prox[finger] + (dist[finger] if k > 0 else 0.0)
            pose[:, j] = (s * flex[k])[:, None] * frame.axes[finger][k][None] + spread[finger][k]
    return pose.reshape(B, 48)


def grasp_object(
    layer: HandLayer,
    betas: np.ndarray,
    shape: Shape,
    rng: np.random.Generator,
    *,
    gap_mm: float = 0.5,
    contact_mm: float = 1.0,
    grid: int = 12,
    bisect: int = 5,
) -> Grasp:
    """Grasp ``shape`` with the hand of ``layer`` (``use_pca=False``, wrist-centred) and shape
    ``betas (10,)``; returns a :class:`Grasp` (mm, flat hand frame)."""
    if layer.use_pca:
        raise ValueError("layer: expected a HandLayer with use_pca=False (45 joint axis-angles)")
    dev = layer.v_template.device
    beta_t = torch.as_tensor(np.asarray(betas, dtype=np.float32), device=dev)[None]

    def forward(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with torch.no_grad():
            out = layer(
                torch.as_tensor(poses, dtype=torch.float32, device=dev),
                beta_t.expand(len(poses), -1),
            )
        return out.verts.double().cpu().numpy(), out.joints.double().cpu().numpy()

    _, flat_j = forward(np.zeros((1, 48)))
    frame = hand_frame(flat_j[0], layer.side)
    fingers = list(FINGER_JOINTS)
    spread = {f: rng.normal(0.0, 0.05, size=(3, 3)) for f in fingers}

    # Object orientation: elongated objects lie across the palm (main axis ~ t), jittered.
    axis_z = shape.verts.max(0)[2] - shape.verts.min(0)[2]
    axis_xy = max(np.ptp(shape.verts[:, 0]), np.ptp(shape.verts[:, 1]))
    basis = np.stack([frame.d, frame.n, frame.t], axis=1)  # model x,y,z -> d, n, t
    if shape.category != "sphere" and axis_z > 1.2 * axis_xy:
        R = basis @ _small_rotation(rng, 0.35) @ _rot_about_z(rng.uniform(0, 2 * np.pi))
    else:
        R = random_rotation(rng)
    # Slide the object along the palm normal so it just touches the palm (gap_mm).
    slide = rng.uniform(-0.25, 0.25) * 30.0 * frame.t + rng.uniform(-0.1, 0.2) * 30.0 * frame.d
    anchor = frame.palm + slide

    box_lo = shape.verts.min(axis=0).astype(np.float64)
    box_hi = shape.verts.max(axis=0).astype(np.float64)

    def min_sdf(center: np.ndarray, verts: np.ndarray) -> np.ndarray:
        """Signed distance (mm) of hand vertices; exact within 3 mm of the object's bounding
        box, elsewhere the distance to that box (a lower bound, > 3 mm)."""
        local = ((verts - center) @ R / 1000.0).reshape(-1, 3)  # model frame, metres
        gap = np.maximum(np.maximum(box_lo - local, local - box_hi), 0.0)
        out = np.linalg.norm(gap, axis=1)
        near = out < 0.003
        if near.any():
            out[near] = shape.sdf(local[near])
        return out.reshape(verts.shape[:-1]) * 1000.0

    open_v, _ = forward(
        _poses(frame, {f: np.zeros(1) for f in fingers}, {f: np.zeros(1) for f in fingers}, spread)
    )
    lo, hi = 0.0, 250.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if min_sdf(anchor + mid * frame.n, open_v[0]).min() > gap_mm:
            hi = mid
        else:
            lo = mid
    center = anchor + hi * frame.n

    sets = _finger_vertex_sets(np.asarray(layer.weights.cpu().numpy()))
    zeros = {f: np.zeros(grid) for f in fingers}
    s_grid = np.linspace(0.0, 1.0, grid)

    def first_contact(
        prox_batch: dict[str, np.ndarray],
        dist_batch: dict[str, np.ndarray],
        which: int,
        values: np.ndarray,
    ) -> dict[str, tuple[float, float]]:
        v, _ = forward(_poses(frame, prox_batch, dist_batch, spread))
        sd = min_sdf(center, v)  # (B, 778)
        out = {}
        for f in fingers:
            m = sd[:, sets[f][which]].min(axis=1)
            hit = np.nonzero(m <= -contact_mm)[0]
            if len(hit) == 0:
                out[f] = (values[-1], values[-1])
            elif hit[0] == 0:
                out[f] = (values[0], values[0])
            else:
                out[f] = (values[hit[0] - 1], values[hit[0]])
        return out

    def refine(
        bracket: dict[str, tuple[float, float]], base_prox: dict[str, float] | None, which: int
    ) -> dict[str, float]:
        lo_hi = {f: list(b) for f, b in bracket.items()}
        for _ in range(bisect):
            mids = {f: np.array([0.5 * (a + b)]) for f, (a, b) in lo_hi.items()}
            if base_prox is None:
                prox, dist = mids, {f: np.zeros(1) for f in fingers}
            else:
                prox = {f: np.array([base_prox[f]]) for f in fingers}
                dist = mids
            v, _ = forward(_poses(frame, prox, dist, spread))
            sd = min_sdf(center, v)[0]
            for f in fingers:
                if lo_hi[f][0] == lo_hi[f][1]:
                    continue
                if sd[sets[f][which]].min() <= -contact_mm:
                    lo_hi[f][1] = mids[f][0]
                else:
                    lo_hi[f][0] = mids[f][0]
        return {f: lo_hi[f][0] for f in fingers}

    closure_grid = {f: s_grid for f in fingers}
    prox = refine(first_contact(closure_grid, zeros, 0, s_grid), None, 0)
    dist_grid = np.linspace(0.0, 0.6, grid)
    prox_rep = {f: np.full(grid, prox[f]) for f in fingers}
    dist = refine(first_contact(prox_rep, {f: dist_grid for f in fingers}, 1, dist_grid), prox, 1)
    final = _poses(
        frame,
        {f: np.array([prox[f]]) for f in fingers},
        {f: np.array([dist[f]]) for f in fingers},
        spread,
    )
    v, j = forward(final)
    sd = min_sdf(center, v)[0]
    touching = sum(int(sd[sets[f][0]].min() <= 0.5) for f in fingers)
    return Grasp(
        pose=final[0],
        R=R,
        center=center,
        closure={f: prox[f] + dist[f] for f in fingers},
        penetration_mm=float(max(0.0, -sd.min())),
        contact_fingers=touching,
        verts=v[0],
        joints=j[0],
    )


def _rot_about_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _small_rotation(rng: np.random.Generator, scale: float) -> np.ndarray:
    """A rotation of axis-angle ``~ N(0, scale^2 I)`` (radians) -> (3, 3)."""
    return axis_angle_matrix(rng.normal(0.0, scale, size=3))


def random_rotation(rng: np.random.Generator, max_angle_deg: float = 180.0) -> np.ndarray:
    """A rotation matrix (3, 3): uniform on SO(3) for ``max_angle_deg >= 180``; below, the
    same draw with its rotation angle scaled from [0, 180] into [0, max_angle_deg] degrees
    about the same axis (the generator state advances identically either way)."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    if max_angle_deg < 180.0:
        q = q if q[0] >= 0 else -q
        half = np.arccos(np.clip(q[0], -1.0, 1.0)) * max_angle_deg / 180.0
        axis = q[1:] / max(float(np.linalg.norm(q[1:])), 1e-12)
        q = np.concatenate([[np.cos(half)], np.sin(half) * axis])
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
