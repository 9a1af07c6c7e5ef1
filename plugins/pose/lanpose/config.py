"""Configuration dataclasses of the LanPose model, its training and the estimator.

Sizes are in pixels, lengths in metres, angles in degrees unless said otherwise. Nothing here
imports torch.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cell.core.errors import ConfigError

WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
DEFAULT_WEIGHTS = WEIGHTS_DIR / "lanpose.safetensors"

XYZ_SCALE = 0.1
"""Normalised object coordinates: x̃ = x / XYZ_SCALE + 0.5 (metres → [0, 1] for blocks ≤ 10 cm)."""


ASSEMBLY_PARAMS = ("absolute", "relative", "canonical")
"""Parametrisations of the assembly pose the language branch regresses."""


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of the network.

    ``input_res``: ROI side fed to the backbone (px); ``geo_res``: side of the geometric maps
    (mask, XYZ, regions; px); ``n_regions``: surface regions (farthest-point-sampled, + 1
    background class); ``width``: base channel count of the backbone; ``pnp_dim``: Patch-PnP
    conv channels; ``lang_dim``: cross-attention width; ``lang_heads``: attention heads;
    ``text_dim``: width of the text features (MiniLM: 384); ``fusion``: ``"cross_attention"``
    (the paper) or ``"concat"`` (ablation: pooled text broadcast and concatenated);
    ``assembly_param``: ``"absolute"`` (P_assembly in the camera frame, the paper),
    ``"relative"`` (ablation: ΔP = T_base_assembly composed with the estimated base pose) or
    ``"canonical"`` (ΔP relative to the base's view-canonical symmetric frame, which the base
    ROI determines even for symmetric bases; composed with the — depth-refined — base pose);
    ``type_head``: a block-type classifier on the geometric maps; ``action_head``: an action
    classifier on the text features (both trained in stage 3; weights written before they
    existed load with ``False``).
    """

    input_res: int = 64
    geo_res: int = 32
    n_regions: int = 16
    width: int = 32
    pnp_dim: int = 64
    lang_dim: int = 64
    lang_heads: int = 4
    text_dim: int = 384
    fusion: str = "cross_attention"
    assembly_param: str = "absolute"
    type_head: bool = True
    action_head: bool = True

    def __post_init__(self) -> None:
        if self.fusion not in ("cross_attention", "concat"):
            raise ConfigError(f"fusion must be 'cross_attention' or 'concat', got {self.fusion!r}")
        if self.assembly_param not in ASSEMBLY_PARAMS:
            raise ConfigError(f"assembly_param must be one of {ASSEMBLY_PARAMS}, got {self.assembly_param!r}")
        if self.input_res % 16 or self.input_res < 32:
            raise ConfigError(f"input_res must be a multiple of 16 and ≥ 32, got {self.input_res}")
        if self.geo_res not in (self.input_res // 2, self.input_res // 4):
            raise ConfigError(f"geo_res must be input_res/2 or input_res/4, got {self.geo_res}")
        if self.lang_dim % self.lang_heads:
            raise ConfigError("lang_dim must be divisible by lang_heads")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "ModelConfig":
        """Inverse of :meth:`to_dict`; unknown keys are a :class:`ConfigError`."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ConfigError(f"unknown model config keys: {sorted(unknown)}")
        d = dict(d)
        d.setdefault("type_head", False)  # files written before the heads existed
        d.setdefault("action_head", False)
        return cls(**d)


@dataclass(frozen=True)
class ZoomConfig:
    """Dynamic zoom-in (GDR-Net DZI, "uniform"): ROI side = max(w, h) · ``pad_scale`` · U[1 ± scale],
    centre shifted by U[± shift] · (w, h)."""

    pad_scale: float = 1.5
    scale_ratio: float = 0.25
    shift_ratio: float = 0.25


@dataclass(frozen=True)
class TrainConfig:
    """Training of both stages.

    ``stage1_minutes`` / ``stage2_minutes`` / ``stage3_minutes``: wall-time budgets (the step
    counts are derived from them when ``stage1_steps`` / ``stage2_steps`` / ``stage3_steps``
    are 0; stage 3 trains the block-type head); ``batch``: ROIs per step; ``lr``:
    peak Adam learning rate (flat then cosine from ``anneal_from`` of training, with ``warmup``
    steps); ``variants``: DZI crops cached per instance (augmentation); ``val_every``: steps
    between validations; ``threads``: torch intra-op threads; ``max_images``: 0 = all.
    """

    stage1_minutes: float = 40.0
    stage2_minutes: float = 20.0
    stage3_minutes: float = 6.0
    stage1_steps: int = 0
    stage2_steps: int = 0
    stage3_steps: int = 0
    batch: int = 32
    lr: float = 1e-3
    weight_decay: float = 0.0
    anneal_from: float = 0.6
    warmup: int = 200
    variants: int = 3
    val_every: int = 500
    val_images: int = 200
    threads: int = 1
    seed: int = 0
    max_images: int = 0
    min_visib_fract: float = 0.3
    pm_points: int = 200
    refresh_every: int = 0
    zoom: ZoomConfig = field(default_factory=ZoomConfig)


@dataclass(frozen=True)
class LanPoseConfig:
    """Config of the ``lanpose`` pose stage (``[lanpose]`` in cell.toml).

    ``weights``: safetensors file ("" → the shipped weights); ``text_model``: the text encoder
    (``"minilm"`` or a local Hugging Face folder); ``threads``: torch threads at inference
    (0 → leave torch's default); ``pad_scale``: ROI side = max(box w, h) · pad_scale;
    ``snap_gate``: without a known action (neither the grounding's nor the action head's is
    valid for the two blocks), the regressed assembly pose is snapped onto the nearest catalogue
    assembly only when it lies within this distance (m); farther, the regressed pose stays
    (:mod:`cell.core.assembly.snap`).

    With a depth image the estimate is refined from depth, turned to rest on the table plane and
    fitted to the block's catalogue model; the assembly pose is snapped onto the catalogue
    (docs/lanpose.md). That is the stage's one behaviour, not options; the network's own poses
    (the paper's setting) come from :meth:`~cell.plugins.pose.lanpose.estimator.LanPoseEstimator.estimate_network`
    (``cell eval pose --network-only``).
    """

    weights: str = ""
    text_model: str = "minilm"
    threads: int = 0
    pad_scale: float = 1.5
    snap_gate: float = 0.04

    def __post_init__(self) -> None:
        if not (self.snap_gate >= 0 and self.snap_gate < float("inf")):
            raise ConfigError(f"lanpose.snap_gate must be a finite distance ≥ 0 m, got {self.snap_gate!r}")
        if not (self.pad_scale >= 1.0 and self.pad_scale < float("inf")):
            raise ConfigError(f"lanpose.pad_scale must be a finite factor ≥ 1, got {self.pad_scale!r}")
