"""DHANet (Leng et al., ICCV 2023) and its ablation variants, one code path with switches.

Variants (the paper's ablation table, Table 4): ``baseline`` (Hasson et al. 2019),
``dhgc-eu`` (+DHGC, Euclidean), ``dhgc-ihgc-eu`` (+DHGC+IHGC, Euclidean), ``dhgc-h``
(+DHGC, hyperbolic), ``dhgc-ihgc-h`` (+DHGC+IHGC, hyperbolic = DHANet). The Euclidean
variants are the very same layers built with ``manifold=hypergeo.Euclidean()``; ``dhgc-l``
and ``dhgc-ihgc-l`` are the hyperbolic ones on the hyperboloid (``hypergeo.Lorentz``, the
same space in another model: ``train --manifold lorentz``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

import torch
from torch import Tensor, nn

import hypergeo

from ..hand import HandAssets, HandLayer, from_mano_pickle, load_bundled_hand
from ..icosphere import icosphere
from .atlasnet import AtlasNetDecoder
from .encoder import ImageEncoder
from .heads import HandHead, VectorHead
from .refine import OffsetDecoder

#: variant name -> (uses DHGC, uses IHGC, space)
VARIANTS: dict[str, tuple[bool, bool, str | None]] = {
    "baseline": (False, False, None),
    "dhgc-eu": (True, False, "eu"),
    "dhgc-ihgc-eu": (True, True, "eu"),
    "dhgc-h": (True, False, "h"),
    "dhgc-ihgc-h": (True, True, "h"),
    "dhgc-l": (True, False, "l"),
    "dhgc-ihgc-l": (True, True, "l"),
}
#: the paper's row labels of the ablation table
VARIANT_LABELS = {
    "baseline": "Baseline",
    "dhgc-eu": "Baseline+1(EU)",
    "dhgc-ihgc-eu": "Baseline+1+2(EU)",
    "dhgc-h": "Baseline+1(H)",
    "dhgc-ihgc-h": "Baseline+1+2(H)",
    "dhgc-l": "Baseline+1(L)",
    "dhgc-ihgc-l": "Baseline+1+2(L)",
}
#: the models of hyperbolic space the hyperbolic variants can be built on
MANIFOLDS = ("ball", "lorentz")


def on_manifold(variant: str, manifold: str) -> str:
    """The variant ``variant`` with its hyperbolic layers on ``manifold`` (``"ball"``: the
    Poincaré ball, the paper's; ``"lorentz"``: the hyperboloid): ``dhgc-ihgc-h`` <->
    ``dhgc-ihgc-l``, ``dhgc-h`` <-> ``dhgc-l``; the baseline and the Euclidean variants are
    returned unchanged (every variant runs with either)."""
    if manifold not in MANIFOLDS:
        raise ValueError(f"manifold: expected one of {MANIFOLDS}, got {manifold!r}")
    if VARIANTS.get(variant, (None, None, None))[2] not in ("h", "l"):
        return variant
    return variant[:-1] + ("l" if manifold == "lorentz" else "h")


STAGES = ("joint", "object", "hand")


@dataclass(frozen=True)
class DHANetConfig:
    """Architecture hyper-parameters; the defaults are the paper's.

    Attributes:
        variant: one of :data:`VARIANTS`.
        width: ResNet width (64 = ResNet-18 with the 512-d global feature); CPU runs use 16.
        k: neighbourhood size of DHGC and IHGC (must not exceed the vertex count nor the
            pixel count of the deep maps, 8x8 = 64 at 256x256).
        curvature: ``c`` of the hyperbolic variants (the ball, or the hyperboloid, of
            curvature ``-c``).
        learnable_curvature: learn ``c`` (one per branch).
        ncomps: MANO PCA pose components (30).
        mesh_dim: DHGC output size (64: 778x64 and 642x64 mesh features).
        ihgc_dim: IHGC output size (32).
        shallow_dim, deep_dim: channels of the projected image maps (32 and 64).
        graph_scale: mm per tangent unit when the vertices enter the first DHGC as
            ``exp_0(v / graph_scale)`` (400: the 185 mm hand spans tangent norms <= 0.46, so
            the first Möbius layer, which stretches 3-d tangents about 2.7x into 64-d,
            starts at radii <= tanh(1.3) = 0.86 instead of at the boundary).
        coord_scale: mm per unit of the vertex coordinates the offset decoder reads (100).
        offset_scale: mm per unit of the refinement offsets (10).
        mano: path of an official MANO pickle (``MANO_RIGHT.pkl``) for the hand layer, or
            None for the bundled procedural hand.
        atlas_tanh: AtlasNet's output is ``200 tanh(.)`` mm (bounded; the default here) or,
            with False, obman_train's ``200 (.)`` (``atlas_use_tanh=False``; needed to load
            its released weights).
        hand_hidden: hidden sizes of the MANO-parameter MLP (None: ``(2F, F/2)``, 1024-256
            at F = 512; obman_train's ``--hidden_neurons`` to load a model trained with
            other sizes).
    """

    variant: str = "dhgc-ihgc-h"
    width: int = 64
    k: int = 16
    curvature: float = 1.0
    learnable_curvature: bool = False
    ncomps: int = 30
    mesh_dim: int = 64
    ihgc_dim: int = 32
    shallow_dim: int = 32
    deep_dim: int = 64
    graph_scale: float = 400.0
    coord_scale: float = 100.0
    offset_scale: float = 10.0
    mano: str | None = None
    atlas_tanh: bool = True
    hand_hidden: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"variant: expected one of {sorted(VARIANTS)}, got {self.variant!r}")
        for name in ("graph_scale", "coord_scale", "offset_scale"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(
                    f"{name}: expected a positive length in mm, got {getattr(self, name)}"
                )
        for name in ("width", "k", "ncomps", "mesh_dim", "ihgc_dim"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}: expected a positive integer, got {getattr(self, name)}")
        if self.hand_hidden is not None:
            object.__setattr__(self, "hand_hidden", tuple(int(h) for h in self.hand_hidden))
            if not self.hand_hidden or min(self.hand_hidden) < 1:
                raise ValueError(f"hand_hidden: expected positive sizes, got {self.hand_hidden}")
        if not self.curvature > 0:
            raise ValueError(
                f"curvature: expected c > 0 (ball of curvature -c), got {self.curvature}"
            )

    def as_dict(self) -> dict[str, Any]:
        """Plain dict (stored in checkpoints; tuples as lists)."""
        d = asdict(self)
        if d["hand_hidden"] is not None:
            d["hand_hidden"] = list(d["hand_hidden"])
        return d


class DHANetOutput(NamedTuple):
    """Model outputs, millimetres, hand-root-relative camera axes.

    ``hand_verts (B, 778, 3)``, ``hand_joints (B, 21, 3)`` final (refined for DHANet);
    ``hand_verts_init``, ``hand_joints_init`` the MANO meshes of the baseline decoder;
    ``hand_pose (B, 3 + ncomps)``, ``hand_betas (B, 10)``; ``obj_verts (B, 642, 3)`` final,
    ``obj_verts_init`` the placed AtlasNet mesh; ``obj_trans (B, 3)`` and ``obj_scale (B,)``
    mm; ``refined`` whether a refinement stage ran (False for the baseline).
    """

    hand_verts: Tensor
    hand_joints: Tensor
    hand_verts_init: Tensor
    hand_joints_init: Tensor
    hand_pose: Tensor
    hand_betas: Tensor
    obj_verts: Tensor
    obj_verts_init: Tensor
    obj_trans: Tensor
    obj_scale: Tensor
    refined: bool


def joint_vertex_matrix(layer: HandLayer, assets: HandAssets) -> Tensor:
    """The linear map ``A (21, V)`` with ``joints = A @ verts`` at rest: J_regressor rows and
    fingertip one-hots, in the layer's output joint order (found by exact matching at zero
    pose and shape, so it follows whatever order the layer uses).

    Used to move the joints with the refinement offsets: ``J' = J + A @ (V' - V)``.
    """
    dev = layer.faces.device
    jreg = torch.as_tensor(assets.J_regressor, dtype=torch.float32, device=dev)
    tips = torch.as_tensor(assets.fingertip_ids, dtype=torch.long, device=dev)
    n_verts = jreg.shape[1]
    cand = torch.cat([jreg, torch.eye(n_verts, device=dev)[tips]], 0)  # (21, V)
    with torch.no_grad():
        pose = torch.zeros(1, 3 + layer.ncomps if layer.use_pca else 48, device=dev)
        out = layer(pose, torch.zeros(1, 10, device=dev))
        pos = cand @ out.verts[0]
        d = torch.cdist(out.joints[0], pos)
        err, idx = d.min(1)
    if err.max() > 1e-2 or idx.unique().numel() != idx.numel():
        raise ValueError(
            "layer: its joints are not J_regressor rows and fingertip vertices "
            f"(max mismatch {float(err.max()):.3g} mm)"
        )
    return cand[idx]


class MeshRefiner(nn.Module):
    """One branch's refinement: 2 x DHGC on the initial mesh, optional IHGC, offset decoder.

    .. math::
        h = \\mathrm{DHGC}_2(\\mathrm{DHGC}_1(\\exp_0(v / r_g))), \\quad
        g = \\mathrm{IHGC}(h, F_{s}, F_{d}, F_{d'}) \\text{ or } \\log_0(h), \\quad
        v' = v + \\mathrm{OffsetDecoder}(g, f, v)

    On the hyperboloid (``space="l"``) the vertices enter as ``exp_0(2 v / r_g)`` and
    leave as ``log_0(h) / 2`` (:meth:`~hypergeo.Manifold.expmap0_features`): the tangent
    features at the hyperboloid's origin are twice the ball's for the same point (the ball's
    metric there is ``4 g^E``), so both models start from the same points and, at the same
    weights, the DHGC-only variants compute the same function (the IHGC's attention reads
    tangent features and is the same construction, not the same function).

    Shapes:
        ``verts (B, N, 3)`` mm, ``feat (B, F)``, maps ``(B, C, H, W)`` -> ``(B, N, 3)`` mm.
    """

    def __init__(self, cfg: DHANetConfig, feat_dim: int, use_ihgc: bool, space: str) -> None:
        super().__init__()
        self.feature_scale = 2.0 if space == "l" else 1.0
        if space == "h":
            self.manifold: nn.Module = hypergeo.PoincareBall(
                c=cfg.curvature, learnable=cfg.learnable_curvature
            )
        elif space == "l":
            self.manifold = hypergeo.Lorentz(c=cfg.curvature, learnable=cfg.learnable_curvature)
        else:
            self.manifold = hypergeo.Euclidean()
        self.graph_scale = cfg.graph_scale
        self.dhgc1 = hypergeo.nn.DHGC(3, cfg.mesh_dim, k=cfg.k, manifold=self.manifold)
        self.dhgc2 = hypergeo.nn.DHGC(cfg.mesh_dim, cfg.mesh_dim, k=cfg.k, manifold=self.manifold)
        self.ihgc: nn.Module | None = None
        vert_dim = cfg.mesh_dim
        if use_ihgc:
            self.ihgc = hypergeo.nn.IHGC(
                cfg.mesh_dim,
                cfg.shallow_dim,
                cfg.deep_dim,
                cfg.deep_dim,
                cfg.ihgc_dim,
                k=cfg.k,
                manifold=self.manifold,
            )
            vert_dim = cfg.ihgc_dim
        self.decoder = OffsetDecoder(vert_dim, feat_dim, cfg.coord_scale, cfg.offset_scale)

    def forward(
        self,
        verts: Tensor,
        feat: Tensor,
        shallow: Tensor | None = None,
        deep_self: Tensor | None = None,
        deep_other: Tensor | None = None,
    ) -> Tensor:
        """Refined vertices ``(B, N, 3)`` mm from the initial ``verts (B, N, 3)`` mm."""
        fs = self.feature_scale
        x = self.manifold.expmap0_features(verts * (fs / self.graph_scale))
        h = self.dhgc2(self.dhgc1(x))
        if self.ihgc is not None:
            g = self.ihgc(h, shallow, deep_self, deep_other)
        else:
            g = self.manifold.logmap0_features(h)
            if fs != 1.0:
                g = g / fs
        refined, _ = self.decoder(verts, g, feat)
        return refined


class DHANet(nn.Module):
    """Two-branch hand-object reconstruction network; see :data:`VARIANTS`.

    Hand branch: ResNet-18 -> pooled ``f_h`` -> MLP -> MANO ``(pose, betas)`` -> hand mesh
    (778 vertices). Object branch: ResNet-18 -> ``f_o`` -> AtlasNet on the icosphere (642
    vertices), placed as ``s * u + t`` by the scale and translation heads on ``f_h``.
    Refining variants add per branch two DHGC layers on the initial mesh, optionally the
    IHGC (hand: shallow hand map, Q = deep hand, K = deep object; object: shallow object
    map, Q = deep object, K = deep hand) and an offset decoder on
    ``[vertex feature, global feature, vertex xyz]``.

    Args:
        cfg: :class:`DHANetConfig`.
        hand_assets: MANO-format buffers; default ``cfg.mano`` if set, else the bundled
            procedural right hand.

    Shapes:
        ``image: (B, 3, H, W)`` (pixels / 255 - 0.5; H = W = 256 in the paper) ->
        :class:`DHANetOutput`.
    """

    def __init__(self, cfg: DHANetConfig | None = None, hand_assets: HandAssets | None = None):
        super().__init__()
        self.cfg = cfg = cfg or DHANetConfig()
        use_dhgc, use_ihgc, space = VARIANTS[cfg.variant]
        self.hand_encoder = ImageEncoder(cfg.width, cfg.shallow_dim, cfg.deep_dim, use_ihgc)
        self.obj_encoder = ImageEncoder(cfg.width, cfg.shallow_dim, cfg.deep_dim, use_ihgc)
        feat = self.hand_encoder.out_channels
        if hand_assets is not None:
            assets = hand_assets
        elif cfg.mano is not None:
            assets = from_mano_pickle(cfg.mano)
        else:
            assets = load_bundled_hand("right")
        self.hand_head = HandHead(feat, cfg.ncomps, hidden=cfg.hand_hidden)
        self.hand_layer = HandLayer(assets, ncomps=cfg.ncomps, use_pca=True, flat_hand_mean=True)
        self.register_buffer(
            "joint_matrix", joint_vertex_matrix(self.hand_layer, assets), persistent=False
        )
        self.atlas = AtlasNetDecoder(feat, out_factor=200.0, use_tanh=cfg.atlas_tanh)
        verts, faces = icosphere(3)
        self.register_buffer("obj_template", torch.as_tensor(verts, dtype=torch.float32))
        self.register_buffer("obj_faces", torch.as_tensor(faces, dtype=torch.long))
        # object placement, in units of the 200 mm output factor: 0.25 -> 50 mm radius
        self.trans_head = VectorHead(feat, 3)
        self.scale_head = VectorHead(feat, 1, bias_init=0.25)
        self.hand_refine: MeshRefiner | None = None
        self.obj_refine: MeshRefiner | None = None
        if use_dhgc:
            assert space is not None
            self.hand_refine = MeshRefiner(cfg, feat, use_ihgc, space)
            self.obj_refine = MeshRefiner(cfg, feat, use_ihgc, space)
        self.stage = "joint"
        self._frozen: list[nn.Module] = []

    @property
    def hand_faces(self) -> Tensor:
        """MANO faces ``(F, 3)`` int64."""
        return self.hand_layer.faces

    # ---- staged training -----------------------------------------------------------------

    def branch_modules(self, stage: str) -> list[nn.Module]:
        """Modules trained in ``stage``: ``joint`` all; ``object`` the object branch plus the
        hand encoder's backbone and deep projection (they feed the translation/scale heads
        and the object IHGC's keys); ``hand`` the hand encoder, MANO head and hand refiner."""
        if stage not in STAGES:
            raise ValueError(f"stage: expected one of {STAGES}, got {stage!r}")
        hand = [self.hand_encoder, self.hand_head, self.hand_refine]
        obj = [self.obj_encoder, self.atlas, self.trans_head, self.scale_head, self.obj_refine]
        if stage == "joint":
            mods = hand + obj
        elif stage == "hand":
            mods = hand
        else:
            mods = [*obj, self.hand_encoder.backbone, self.hand_encoder.deep_proj]
        return [m for m in mods if m is not None]

    def set_stage(self, stage: str) -> None:
        """Freeze everything but :meth:`branch_modules` (``requires_grad`` off, batch norm in
        eval mode so frozen statistics stay fixed). The ImageNet ``fc`` layers stay frozen."""
        trained = self.branch_modules(stage)
        self.requires_grad_(False)
        for m in trained:
            m.requires_grad_(True)
        for enc in (self.hand_encoder, self.obj_encoder):
            enc.backbone.fc.requires_grad_(False)
        keep = {id(p) for m in trained for p in m.parameters()}
        self._frozen = [
            m
            for m in self.modules()
            if isinstance(m, nn.modules.batchnorm._BatchNorm)
            and not any(id(p) in keep for p in m.parameters(recurse=False))
        ]
        self.stage = stage
        self.train(self.training)

    def train(self, mode: bool = True) -> DHANet:
        """As :meth:`nn.Module.train`, keeping frozen batch norms in eval mode."""
        super().train(mode)
        for m in self._frozen:
            m.eval()
        return self

    # ---- forward -------------------------------------------------------------------------

    def forward(self, image: Tensor) -> DHANetOutput:
        """``image (B, 3, H, W)`` -> :class:`DHANetOutput` (mm, hand-root-relative)."""
        if image.dim() != 4 or image.shape[1] != 3:
            raise ValueError(f"image: expected (B, 3, H, W), got {tuple(image.shape)}")
        fh = self.hand_encoder(image)
        fo = self.obj_encoder(image)
        pose, betas = self.hand_head(fh.global_feat)
        hand = self.hand_layer(pose, betas)
        shape = self.atlas(self.obj_template, fo.global_feat)
        out_factor = self.atlas.out_factor
        trans = out_factor * self.trans_head(fh.global_feat)
        scale_factor = self.scale_head(fh.global_feat)
        obj_init = scale_factor.unsqueeze(1) * shape + trans.unsqueeze(1)
        scale = out_factor * scale_factor.squeeze(1)
        hand_verts, hand_joints, obj_verts = hand.verts, hand.joints, obj_init
        if self.hand_refine is not None and self.obj_refine is not None:
            hand_verts = self.hand_refine(hand.verts, fh.global_feat, fh.shallow, fh.deep, fo.deep)
            hand_joints = hand.joints + torch.einsum(
                "jv,bvd->bjd", self.joint_matrix, hand_verts - hand.verts
            )
            obj_verts = self.obj_refine(obj_init, fo.global_feat, fo.shallow, fo.deep, fh.deep)
        return DHANetOutput(
            hand_verts,
            hand_joints,
            hand.verts,
            hand.joints,
            pose,
            betas,
            obj_verts,
            obj_init,
            trans,
            scale,
            self.hand_refine is not None,
        )
