"""Deterministic builder of the bundled procedural right hand (MANO buffer layout).

Run ``python -m examples.dhanet.hand.build_hand`` (``--out PATH``; the default overwrites the
shipped ``examples/dhanet/hand/assets/procedural_right.npz``).

The mesh is a closed quad mesh (triangulated), genus 0, with exactly MANO's 778 vertices and
therefore ``2 * 778 - 4 = 1552`` triangles (MANO has 1538 because its wrist is open; this hand
is watertight, closed by a wrist cap). Frame (metres, wrist joint at the origin): ``+x`` from
the wrist to the fingers, ``+y`` dorsal (the palm faces ``-y``), ``+z`` towards the little
finger, so the thumb is on the ``-z`` side: a right hand. Construction:

* palm: 11 rings of 26 vertices from the wrist to the knuckles (rounded-rectangle sections),
  closed at the wrist by a 11 x 2 quad cap; the top ring is formed by the four finger base
  loops, joined by web quads between the fingers;
* four fingers: tubes of 8-vertex rings (12 rings each, one at every PIP/DIP joint), a
  rounded tip closed by one tip vertex; the thumb leaves the radial-palmar palm wall through an
  8-vertex hole (11 rings);
* joints: ring centroids (wrist ring, finger base loop = MCP, PIP and DIP rings, thumb MCP/IP
  rings), the thumb CMC by Gaussian weights over the nearest vertices: ``J_regressor`` rows
  are convex weights over vertices;
* skinning weights: smoothstep blends between consecutive bones along each digit (windows of
  28/20/16 mm at the MCP/PIP/DIP), a Gaussian thenar blend for the thumb's CMC that the
  thumb's first rings continue;
* shape space: ten linear displacement fields (overall size, finger length, palm width,
  thickness, palm length, thumb length, finger girth, index-vs-ring length, little-finger
  length, palm padding), scaled so that one unit changes the feature by a few per cent;
* pose blend shapes: zero (pure LBS; no corrective offsets are learned without scans);
* pose space: principal axes of 4000 sampled grasps (coupled flexion DIP = 2/3 PIP, joint
  limits, abduction shrinking with closure, thumb opposition), computed about the flat hand
  (uncentred second moment) so that ``flat_hand_mean=True`` spans the grasps best.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .assets import BUNDLED_RIGHT, HandAssets

__all__ = ["build_procedural_hand", "main"]

# Digits in palm-column order (index at -z next to the thumb) and their MANO joint ids.
_FINGERS = ("index", "middle", "ring", "pinky")
_MANO_JOINTS = {"index": (1, 2, 3), "middle": (4, 5, 6), "pinky": (7, 8, 9), "ring": (10, 11, 12)}
_THUMB_JOINTS = (13, 14, 15)
_PARENTS = np.array([-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14], dtype=np.int64)
_FINGER_Z = {"index": -0.0285, "middle": -0.0095, "ring": 0.0095, "pinky": 0.0283}
_FINGER_MCP_X = {"index": 0.087, "middle": 0.090, "ring": 0.087, "pinky": 0.080}
_FINGER_SEG = {  # proximal, middle, distal (to the tip surface), metres
    "index": (0.041, 0.025, 0.021),
    "middle": (0.045, 0.028, 0.022),
    "ring": (0.042, 0.027, 0.021),
    "pinky": (0.033, 0.020, 0.019),
}
_FINGER_WIDTH = {"index": 0.0195, "middle": 0.0198, "ring": 0.0186, "pinky": 0.0168}
_FINGER_SPREAD_DEG = {"index": -3.0, "middle": 0.0, "ring": 4.0, "pinky": 9.0}
_RING_PARAMS = (  # ring positions per segment, fractions of the segment (last = the joint)
    (0.22, 0.46, 0.72, 1.0),
    (0.36, 0.68, 1.0),
    (0.2, 0.42, 0.62, 0.8, 0.93),
)
_THUMB_RING_PARAMS = ((0.3, 0.55, 0.8, 1.0), (0.36, 0.68, 1.0), (0.3, 0.58, 0.8, 0.93))
_PALM_RINGS = 11
_PALM_COLS = 12
_THUMB_LEVEL, _THUMB_POS = 3, 24  # palm ring level and ring position of the thumb hole centre
_N_GRASPS = 4000


def _smoothstep(u: np.ndarray) -> np.ndarray:
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _ring_angles() -> np.ndarray:
    """Angles of the 8 ring vertices: dorsal-radial, dorsal, dorsal-ulnar, ulnar, palmar..."""
    return np.deg2rad(135.0 - 45.0 * np.arange(8))


def _section(psi: np.ndarray, a: float, b: float, square: float = 1.0) -> tuple[np.ndarray, ...]:
    c, s = np.cos(psi), np.sin(psi)
    return a * np.sign(c) * np.abs(c) ** square, b * np.sign(s) * np.abs(s) ** square


class _MeshBuilder:
    """Vertices with per-vertex bookkeeping (digit, arclength), and quads."""

    def __init__(self) -> None:
        self.verts: list[np.ndarray] = []
        self.digit: list[int] = []  # -1 palm / cap, 0..3 fingers, 4 thumb
        self.arc: list[float] = []  # distance from the digit's base loop (negative in the palm)
        self.axis_pt: list[np.ndarray] = []  # centre of the ring the vertex lies on
        self.axis_dir: list[np.ndarray] = []
        self.quads: list[tuple[int, int, int, int]] = []

    def add(self, p: np.ndarray, digit: int, arc: float, centre: np.ndarray, d: np.ndarray) -> int:
        self.verts.append(np.asarray(p, dtype=np.float64))
        self.digit.append(digit)
        self.arc.append(arc)
        self.axis_pt.append(np.asarray(centre, dtype=np.float64))
        self.axis_dir.append(np.asarray(d, dtype=np.float64))
        return len(self.verts) - 1

    def band(self, r0: list[int], r1: list[int]) -> None:
        n = len(r0)
        for j in range(n):
            self.quads.append((r0[j], r0[(j + 1) % n], r1[(j + 1) % n], r1[j]))


def _tube(
    mb: _MeshBuilder,
    loop: list[int],
    digit: int,
    centres: np.ndarray,
    tangents: np.ndarray,
    up: np.ndarray,
    radii: np.ndarray,
    arcs: np.ndarray,
    tip: np.ndarray,
    psi: np.ndarray | None = None,
) -> tuple[list[list[int]], int]:
    """Rings along a centreline from an 8-vertex loop, closed by one tip vertex."""
    if psi is None:  # angles of the loop vertices in the first ring's frame, evenly respaced
        e2 = _unit(up - np.dot(up, tangents[0]) * tangents[0])
        e1 = np.cross(tangents[0], e2)
        rel = np.array([mb.verts[i] for i in loop]) - np.mean([mb.verts[i] for i in loop], 0)
        raw = np.unwrap(np.arctan2(rel @ e2, rel @ e1))
        step = np.sign(raw[-1] - raw[0]) * 2 * np.pi / 8
        psi = raw[0] + step * np.arange(8)
    rings = [loop]
    for c, t, (a, b), s in zip(centres, tangents, radii, arcs, strict=True):
        e2 = _unit(up - np.dot(up, t) * t)
        e1 = np.cross(t, e2)
        x, y = _section(psi, a, b, 0.9)
        ring = [mb.add(c + x[j] * e1 + y[j] * e2, digit, s, c, t) for j in range(8)]
        mb.band(rings[-1], ring)
        rings.append(ring)
    last = rings[-1]
    t_id = mb.add(tip, digit, arcs[-1] + np.linalg.norm(tip - centres[-1]), tip, tangents[-1])
    for j in (0, 2, 4, 6):
        mb.quads.append((last[j], last[j + 1], last[(j + 2) % 8], t_id))
    return rings, t_id


def _digit_profile(
    seg: tuple[float, float, float], params, w: float, h: float, wb: float, hb: float
):
    """Arclengths and (half-width, half-height) of the rings of a digit."""
    arcs, radii = [], []
    start = 0.0
    for k, (length, fr) in enumerate(zip(seg, params, strict=True)):
        for f in fr:
            s = start + f * length
            taper = 1.0 - 0.15 * s / sum(seg)
            web = _smoothstep(np.array(s / 0.012))
            a = (1 - web) * wb / 2 + web * w / 2 * taper
            b = (1 - web) * hb / 2 + web * h / 2 * taper
            if k == 2 and f > 0.45:  # rounded tip: quarter ellipse
                q = np.sqrt(max(1.0 - ((f - 0.45) / 0.55) ** 2, 0.0))
                a, b = a * q, b * q
            arcs.append(s)
            radii.append((float(a), float(b)))
        start += length
    return np.array(arcs), np.array(radii)


def _build_mesh() -> tuple[_MeshBuilder, dict]:
    mb = _MeshBuilder()
    info: dict = {"rings": {}, "tips": {}}
    psi = _ring_angles()
    y_axis = np.array([0.0, 1.0, 0.0])
    hb = 0.024  # knuckle-level palm thickness
    # -- top row (finger base loops = MCP level)
    D, P, M = {}, {}, {}
    dirs = {}
    for i, f in enumerate(_FINGERS):
        ang = np.deg2rad(_FINGER_SPREAD_DEG[f])
        d = np.array([np.cos(ang), 0.0, np.sin(ang)])
        dirs[f] = d
        e1 = np.cross(d, y_axis)
        m = np.array([_FINGER_MCP_X[f], 0.001, _FINGER_Z[f]])
        wb = 0.0186 if f != "pinky" else 0.0172
        x, y = _section(psi, wb / 2, hb / 2, 0.7)
        pos = [m + x[j] * e1 + y[j] * y_axis for j in range(8)]
        cols = (3 * i, 3 * i + 1, 3 * i + 2)
        ids = [mb.add(p, i, 0.0, m, d) for p in pos]
        D[cols[0]], D[cols[1]], D[cols[2]] = ids[0], ids[1], ids[2]
        M[cols[2]], P[cols[2]], P[cols[1]], P[cols[0]], M[cols[0]] = ids[3:8]
        info["rings"][f] = [ids]
        info[f"mcp_{f}"] = m
    top = [D[c] for c in range(12)] + [M[11]] + [P[c] for c in range(11, -1, -1)] + [M[0]]
    top_pos = np.array([mb.verts[i] for i in top])
    # web quads between neighbouring fingers
    for i in range(3):
        a, b = 3 * i + 2, 3 * i + 3
        mb.quads.append((D[a], D[b], M[b], M[a]))
        mb.quads.append((M[a], M[b], P[b], P[a]))
    # -- palm rings (level 0 = wrist .. 10 = top)
    zt = top_pos[:, 2]
    z_mid = 0.5 * (zt.max() + zt.min())
    half_top = 0.5 * (zt.max() - zt.min())
    rings: list[list[int]] = []
    for lev in range(_PALM_RINGS - 1):
        t = lev / (_PALM_RINGS - 1)
        W = 0.060 + (0.083 - 0.060) * _smoothstep(np.array(t / 0.6))
        T = 0.036 - 0.008 * t
        ring = []
        for j in range(26):
            if lev == _THUMB_LEVEL and j == _THUMB_POS:
                ring.append(-1)
                continue
            zr = (zt[j] - z_mid) / half_top
            z = zr * W / 2 * (0.97 if abs(zr) > 0.99 else 1.0)
            side = 1.0 if j < 12 else (-1.0 if 12 < j < 25 else 0.0)
            y = side * T / 2 * max(1.0 - abs(zr) ** 4, 0.0) ** 0.25
            if side < 0:
                y -= 0.004 * np.sin(np.pi * t) * (1.0 - 0.5 * abs(zr))  # palm pad
            gen = np.array([t * top_pos[j, 0], y, z + z_mid])
            beta = float(_smoothstep(np.array((t - 0.45) / 0.55)))
            p = (1 - beta) * gen + beta * np.array([t * top_pos[j, 0], *top_pos[j, 1:]])
            ring.append(mb.add(p, -1, p[0] - top_pos[j, 0], p, np.array([1.0, 0, 0])))
        rings.append(ring)
    rings.append(top)
    info["palm_rings"] = rings
    for lev in range(_PALM_RINGS - 1):
        r0, r1 = rings[lev], rings[lev + 1]
        for j in range(26):
            q = (r0[j], r0[(j + 1) % 26], r1[(j + 1) % 26], r1[j])
            if -1 in q:
                continue
            mb.quads.append(q)
    # -- wrist cap
    r0 = rings[0]
    dcol = [r0[c] for c in range(12)]
    pcol = [r0[24 - c] for c in range(12)]
    mcol = [r0[25]]
    for c in range(1, 11):
        p = 0.5 * (mb.verts[dcol[c]] + mb.verts[pcol[c]])
        p[0] -= 0.006 * np.sin(np.pi * c / 11)
        mcol.append(mb.add(p, -1, -1.0, p, np.array([1.0, 0, 0])))
    mcol.append(r0[12])
    for c in range(11):
        mb.quads.append((dcol[c], dcol[c + 1], mcol[c + 1], mcol[c]))
        mb.quads.append((mcol[c], mcol[c + 1], pcol[c + 1], pcol[c]))
    # -- fingers
    for i, f in enumerate(_FINGERS):
        d, m = dirs[f], info[f"mcp_{f}"]
        w = _FINGER_WIDTH[f]
        arcs, radii = _digit_profile(_FINGER_SEG[f], _RING_PARAMS, w, 0.86 * w, 0.0186, hb)
        centres = m + arcs[:, None] * d + np.array([0, 0.001, 0]) * (1 - arcs[:, None] / arcs[-1])
        tangents = np.repeat(d[None], len(arcs), 0)
        tip = m + sum(_FINGER_SEG[f]) * d + np.array([0.0, 0.0005, 0.0])
        frs, tip_id = _tube(
            mb, info["rings"][f][0], i, centres, tangents, y_axis, radii, arcs, tip, psi
        )
        info["rings"][f] = frs
        info["tips"][f] = tip_id
        info[f"arcs_{f}"] = arcs
    # -- thumb
    lt, pt = _THUMB_LEVEL, _THUMB_POS
    loop = [
        rings[lt - 1][pt - 1], rings[lt - 1][pt], rings[lt - 1][pt + 1], rings[lt][pt + 1],
        rings[lt + 1][pt + 1], rings[lt + 1][pt], rings[lt + 1][pt - 1], rings[lt][pt - 1],
    ]  # fmt: skip
    loop_pos = np.array([mb.verts[i] for i in loop])
    p0 = loop_pos.mean(0)
    n_out = _unit(np.array([0.0, -0.55, -1.0]))
    p_mcp = np.array([0.050, -0.015, -0.047])
    d_t = _unit(np.array([0.82, -0.08, -0.52]))
    ctrl = p0 + 0.014 * n_out
    seg_t = (np.linalg.norm(p_mcp - p0) * 1.05, 0.030, 0.026)
    arcs, centres, tangents, radii = [], [], [], []
    for u in _THUMB_RING_PARAMS[0]:
        c = (1 - u) ** 2 * p0 + 2 * u * (1 - u) * ctrl + u**2 * p_mcp
        tg = _unit(2 * (1 - u) * (ctrl - p0) + 2 * u * (p_mcp - ctrl))
        arcs.append(u * seg_t[0])
        centres.append(c)
        tangents.append(_unit(tg + (u**2) * d_t))
        radii.append((0.0150 - 0.0035 * u, 0.0130 - 0.0025 * u))
    start = seg_t[0]
    for k in (1, 2):
        for u in _THUMB_RING_PARAMS[k]:
            s = start + u * seg_t[k]
            r = 0.0114 - 0.0012 * (s - seg_t[0]) / (seg_t[1] + seg_t[2])
            q = np.sqrt(max(1.0 - ((u - 0.45) / 0.55) ** 2, 0.0)) if (k == 2 and u > 0.45) else 1.0
            arcs.append(s)
            centres.append(p_mcp + (s - seg_t[0]) * d_t)
            tangents.append(d_t)
            radii.append((r * q, 0.9 * r * q))
        start += seg_t[k]
    tip = p_mcp + (seg_t[1] + seg_t[2]) * d_t
    up_t = _unit(np.array([0.0, 0.75, -0.66]))
    trs, tip_id = _tube(
        mb, loop, 4, np.array(centres), np.array(tangents), up_t, np.array(radii),
        np.array(arcs), tip,
    )  # fmt: skip
    info["rings"]["thumb"] = trs
    info["tips"]["thumb"] = tip_id
    info["arcs_thumb"] = np.array(arcs)
    info["thumb_hole"] = p0
    info["thumb_cmc"] = p0 - 0.011 * n_out + np.array([-0.006, 0.0, 0.0])
    info["thumb_seg"] = seg_t
    info["thumb_dir"] = d_t
    info["dirs"] = dirs
    return mb, info


def _triangulate_oriented(quads: np.ndarray, verts: np.ndarray) -> np.ndarray:
    """Split quads, make the orientation consistent (BFS over faces) and outward."""
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], 0)
    F = len(tris)
    edge_faces: dict[tuple[int, int], list[int]] = {}
    for fi, tri in enumerate(tris):
        for k in range(3):
            a, b = int(tri[k]), int(tri[(k + 1) % 3])
            edge_faces.setdefault((min(a, b), max(a, b)), []).append(fi)
    bad = [e for e, fs in edge_faces.items() if len(fs) != 2]
    if bad:
        raise RuntimeError(f"procedural hand is not closed: {len(bad)} edges without two faces")
    done = np.zeros(F, dtype=bool)
    done[0] = True
    stack = [0]
    while stack:
        fi = stack.pop()
        tri = tris[fi]
        for k in range(3):
            a, b = int(tri[k]), int(tri[(k + 1) % 3])
            for g in edge_faces[(min(a, b), max(a, b))]:
                if g == fi or done[g]:
                    continue
                other = tris[g]
                for m in range(3):  # same directed edge in the neighbour: flip it
                    if other[m] == a and other[(m + 1) % 3] == b:
                        tris[g] = other[::-1]
                        break
                done[g] = True
                stack.append(g)
    v0, v1, v2 = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
    if np.einsum("ij,ij->i", v0, np.cross(v1, v2)).sum() < 0:
        tris = tris[:, ::-1]
    return np.ascontiguousarray(tris, dtype=np.int64)


def _weights_and_regressor(mb: _MeshBuilder, info: dict) -> tuple[np.ndarray, np.ndarray]:
    V = len(mb.verts)
    verts = np.array(mb.verts)
    digit = np.array(mb.digit)
    arc = np.array(mb.arc)
    W = np.zeros((V, 16))
    Jr = np.zeros((16, V))
    windows = (0.014, 0.010, 0.008)
    # palm vertices: finger blend near the knuckles (by the column's finger), thenar blend
    palm = info["palm_rings"]
    col_finger = [c // 3 for c in range(12)] + [3] + [c // 3 for c in range(11, -1, -1)] + [0]
    owner = np.full(V, -1)
    for ring in palm:
        for j, vid in enumerate(ring):
            if vid >= 0 and digit[vid] == -1:
                owner[vid] = col_finger[j]
    for i, f in enumerate(_FINGERS):
        a, b, c = _MANO_JOINTS[f]
        seg = _FINGER_SEG[f]
        s0, s1, s2 = 0.0, seg[0], seg[0] + seg[1]
        sel = (digit == i) | (owner == i)
        s = arc[sel]
        S0 = _smoothstep((s - s0 + windows[0]) / (2 * windows[0]))
        S1 = _smoothstep((s - s1 + windows[1]) / (2 * windows[1]))
        S2 = _smoothstep((s - s2 + windows[2]) / (2 * windows[2]))
        W[sel, 0] += 1 - S0
        W[sel, a] += S0 - S1
        W[sel, b] += S1 - S2
        W[sel, c] += S2
        rings = info["rings"][f]
        arcs = info[f"arcs_{f}"]
        k_pip = int(np.argmin(np.abs(arcs - s1))) + 1
        k_dip = int(np.argmin(np.abs(arcs - s2))) + 1
        for joint, k in ((a, 0), (b, k_pip), (c, k_dip)):
            Jr[joint, rings[k]] = 1.0 / 8
    rest = (W.sum(1) == 0) & (digit == -1)
    W[rest, 0] = 1.0  # wrist cap
    # thumb
    t0, t1, t2 = _THUMB_JOINTS
    seg = info["thumb_seg"]
    sel = digit == 4
    s = arc[sel]
    S1 = _smoothstep((s - seg[0] + 0.010) / 0.020)
    S2 = _smoothstep((s - seg[0] - seg[1] + 0.008) / 0.016)
    W[sel] = 0.0
    W[sel, t0] = 1 - S1
    W[sel, t1] = S1 - S2
    W[sel, t2] = S2
    # the thumb's first rings keep part of the palm's (root) weight: no jump at the hole
    w_root = 0.5 * (1.0 - _smoothstep(s / 0.02))
    W[sel] *= (1.0 - w_root)[:, None]
    W[sel, 0] += w_root
    pal = digit == -1
    g = np.exp(-((np.linalg.norm(verts - info["thumb_hole"], axis=1) / 0.016) ** 2))
    g = np.where(pal, 0.9 * g, 0.0)
    W[pal] *= (1 - g[pal])[:, None]
    W[pal, t0] += g[pal]
    W = W / W.sum(1, keepdims=True)
    Jr[0, palm[0]] = 1.0 / 26
    d = np.linalg.norm(verts - info["thumb_cmc"], axis=1)
    near = np.argsort(d)[:24]
    wts = np.exp(-((d[near] / d[near].max()) ** 2) * 2)
    Jr[t0, near] = wts / wts.sum()
    arcs = info["arcs_thumb"]
    rings = info["rings"]["thumb"]
    Jr[t1, rings[int(np.argmin(np.abs(arcs - seg[0]))) + 1]] = 1.0 / 8
    Jr[t2, rings[int(np.argmin(np.abs(arcs - seg[0] - seg[1]))) + 1]] = 1.0 / 8
    return W, Jr


def _shapedirs(mb: _MeshBuilder, info: dict, joints: np.ndarray) -> np.ndarray:
    V = len(mb.verts)
    v = np.array(mb.verts)
    digit = np.array(mb.digit)
    arc = np.array(mb.arc)
    centre = np.array(mb.axis_pt)
    axis = np.array(mb.axis_dir)
    S = np.zeros((V, 3, 10))
    fing = (digit >= 0) & (digit <= 3)
    thumb = digit == 4
    pos_arc = np.clip(arc, 0.0, None)[:, None]
    S[:, :, 0] = 0.045 * (v - joints[0])  # overall size
    S[fing, :, 1] = 0.06 * pos_arc[fing] * axis[fing]  # finger length
    base = np.zeros((V, 3))
    for i, f in enumerate(_FINGERS):
        base[digit == i] = info[f"mcp_{f}"]
    base[thumb] = info["thumb_hole"]
    base[digit == -1] = v[digit == -1]
    S[:, 2, 2] = 0.06 * base[:, 2]  # palm width (digits shift rigidly with their base)
    S[:, 1, 3] = 0.08 * (v[:, 1] - centre[:, 1] * (digit >= 0))  # thickness
    S[:, 0, 4] = 0.06 * np.minimum(v[:, 0], base[:, 0])  # palm length
    S[thumb, :, 5] = 0.07 * pos_arc[thumb] * axis[thumb]  # thumb length
    girth = fing | thumb
    S[girth, :, 6] = 0.08 * (v[girth] - centre[girth])  # finger girth
    for i, sign in ((0, 1.0), (2, -1.0)):  # index vs ring length (digit ratio)
        sel = digit == i
        S[sel, :, 7] = sign * 0.05 * pos_arc[sel] * axis[sel]
    sel = digit == 3
    S[sel, :, 8] = 0.08 * pos_arc[sel] * axis[sel]  # little-finger length
    palm_pad = (digit == -1) & (v[:, 1] < 0)
    t = np.clip(v[:, 0] / 0.085, 0.0, 1.0)
    S[palm_pad, 1, 9] = -0.0025 * np.sin(np.pi * t[palm_pad])  # palm padding
    return S


def _axis_angle_grasps(info: dict, n: int, rng: np.random.Generator) -> np.ndarray:
    """Sampled plausible grasps as 15 joint axis-angles ``(n, 45)`` (MANO joint order 1..15)."""
    palm_n = np.array([0.0, -1.0, 0.0])
    out = np.zeros((n, 16, 3))
    g = rng.beta(1.4, 1.4, size=n)  # overall closure
    spread = rng.normal(0.0, 1.0, size=n) * (1.0 - g)
    bias = {"index": -0.12, "middle": 0.0, "ring": 0.05, "pinky": 0.1}
    spread_deg = {"index": -7.0, "middle": -1.0, "ring": 5.0, "pinky": 10.0}
    for f in _FINGERS:
        d = info["dirs"][f]
        flex_axis = _unit(np.cross(d, palm_n))
        a, b, c = _MANO_JOINTS[f]
        close = np.clip(g + bias[f] + 0.12 * rng.normal(size=n), -0.12, 1.0)
        mcp = np.clip(
            close * np.deg2rad(85) + rng.normal(0, np.deg2rad(6), n),
            np.deg2rad(-15),
            np.deg2rad(90),
        )
        pip = np.clip(
            close * np.deg2rad(100) + rng.normal(0, np.deg2rad(6), n), 0.0, np.deg2rad(110)
        )
        dip = np.clip(pip * 2 / 3 + rng.normal(0, np.deg2rad(4), n), 0.0, np.deg2rad(80))
        abd = np.deg2rad(spread_deg[f]) * spread + rng.normal(0, np.deg2rad(2), n)
        out[:, a] = mcp[:, None] * flex_axis + abd[:, None] * -palm_n
        out[:, b] = pip[:, None] * flex_axis
        out[:, c] = dip[:, None] * flex_axis
    d_t = info["thumb_dir"]
    towards_palm = _unit(np.array([0.0, -0.8, 0.6]) - np.dot([0.0, -0.8, 0.6], d_t) * d_t)
    flex_t = _unit(np.cross(d_t, towards_palm))
    opp = np.clip(g + 0.15 * rng.normal(size=n), 0.0, 1.0)
    t0, t1, t2 = _THUMB_JOINTS
    out[:, t0] = (
        (opp * np.deg2rad(35))[:, None] * flex_t
        + (opp * np.deg2rad(30) + rng.normal(0, np.deg2rad(5), n))[:, None] * d_t
        + rng.normal(0, np.deg2rad(6), n)[:, None] * towards_palm
    )
    mcp_t = np.clip(
        opp * np.deg2rad(35) + rng.normal(0, np.deg2rad(6), n), np.deg2rad(-10), np.deg2rad(60)
    )
    ip_t = np.clip(
        opp * np.deg2rad(55) + rng.normal(0, np.deg2rad(8), n), np.deg2rad(-15), np.deg2rad(85)
    )
    out[:, t1] = mcp_t[:, None] * flex_t
    out[:, t2] = ip_t[:, None] * flex_t
    return out[:, 1:].reshape(n, 45)


def _pca(poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal axes about the flat hand (rows, signed towards the mean grasp) and the mean."""
    _, _, Vt = np.linalg.svd(poses, full_matrices=True)
    mean = poses.mean(0)
    proj = Vt @ mean  # orient each axis towards the mean grasp (then its largest entry)
    big = Vt[np.arange(45), np.argmax(np.abs(Vt), axis=1)]
    sign = np.where(np.abs(proj) > 1e-6, np.sign(proj), np.sign(big))
    return Vt * sign[:, None], mean


def build_procedural_hand(seed: int = 0) -> HandAssets:
    """Build the procedural right hand deterministically (see the module docstring)."""
    mb, info = _build_mesh()
    verts = np.array(mb.verts)
    if len(verts) != 778:
        raise RuntimeError(f"procedural hand has {len(verts)} vertices, expected 778")
    faces = _triangulate_oriented(np.array(mb.quads, dtype=np.int64), verts)
    W, Jr = _weights_and_regressor(mb, info)
    joints = Jr @ verts
    S = _shapedirs(mb, info, joints)
    rng = np.random.default_rng(seed)
    comps, mean = _pca(_axis_angle_grasps(info, _N_GRASPS, rng))
    tips = [info["tips"][f] for f in ("thumb", "index", "middle", "ring", "pinky")]
    return HandAssets(
        v_template=verts,
        shapedirs=S,
        posedirs=np.zeros((778, 3, 135)),
        J_regressor=Jr,
        weights=W,
        faces=faces,
        kintree_parents=_PARENTS.copy(),
        hands_components=comps,
        hands_mean=mean,
        side="right",
        fingertip_ids=np.array(tips, dtype=np.int64),
    )


def main(argv: list[str] | None = None) -> None:
    """CLI: build the hand and write it as ``.npz``."""
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=BUNDLED_RIGHT, help="output .npz path")
    parser.add_argument("--seed", type=int, default=0, help="seed of the grasp sampler (PCA)")
    args = parser.parse_args(argv)
    assets = build_procedural_hand(seed=args.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    assets.save_npz(args.out)
    print(
        f"wrote {args.out} ({args.out.stat().st_size / 1024:.1f} KiB, {assets.num_verts} verts, "
        f"{len(assets.faces)} faces)"
    )


if __name__ == "__main__":
    main()
