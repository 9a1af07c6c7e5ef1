"""Configuration dataclasses of the ``mdetr`` plugin (no torch here: importing stays cheap).

:class:`MdetrModelConfig` describes the network; :func:`tiny_config` is the CPU-trainable
size shipped in ``weights/``; :func:`full_size_config` is the published MDETR layout
(ResNet-101, d 256, 6+6 layers, 100 queries, 255 token slots, RoBERTa-base 768-d text) that
:mod:`.checkpoint` loads published checkpoints into.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cell.core.errors import ValidationError

WEIGHTS_DIR = Path(__file__).parent / "weights"
DEFAULT_WEIGHTS = WEIGHTS_DIR / "mdetr_tiny.safetensors"


@dataclass(frozen=True)
class MdetrModelConfig:
    """Network hyper-parameters.

    ``backbone``: ``"tiny"`` (from-scratch CNN, stride 16, ``backbone_channels`` per stage) or
    ``"resnet101"`` / ``"resnet50"`` / ``"resnet18"`` (stride 32, frozen BN, the published layout).
    ``image_size``: (W, H) of the network input. ``text_dim``: width of the language model's
    token features. ``num_token_slots``: soft-token positions (the distribution has one more
    slot, "no object", the last). ``query_selection``: initialise the decoder queries from the
    top-k encoder image tokens (two-stage, a convergence aid; off in the published layout),
    with iterative box refinement. ``role_head``: per-text-token role tagger (other/target/base).
    """

    backbone: str = "tiny"
    backbone_channels: tuple[int, ...] = (24, 48, 96, 128)
    image_size: tuple[int, int] = (256, 192)
    hidden_dim: int = 128
    nheads: int = 4
    enc_layers: int = 3
    dec_layers: int = 3
    dim_feedforward: int = 256
    dropout: float = 0.0
    num_queries: int = 10
    num_token_slots: int = 48
    text_dim: int = 384
    contrastive_dim: int = 64
    temperature: float = 0.07
    query_selection: bool = True
    role_head: bool = True

    def __post_init__(self) -> None:
        if self.hidden_dim % self.nheads:
            raise ValidationError("hidden_dim must be divisible by nheads", field="hidden_dim")
        if self.backbone not in ("tiny", "resnet18", "resnet34", "resnet50", "resnet101"):
            raise ValidationError(f"unknown backbone {self.backbone!r}", field="backbone")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able dict."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "MdetrModelConfig":
        """Inverse of :meth:`to_dict` (lists become tuples)."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValidationError(f"unknown model config keys {sorted(unknown)}")
        kwargs: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        return cls(**kwargs)


def tiny_config(**overrides: Any) -> MdetrModelConfig:
    """The CPU-trainable configuration (defaults of :class:`MdetrModelConfig`)."""
    return MdetrModelConfig(**overrides)


def full_size_config(**overrides: Any) -> MdetrModelConfig:
    """The published MDETR layout (ResNet-101 + RoBERTa-base): d 256, 8 heads, 6+6 layers, FFN
    2048, 100 queries, 255 token slots (+ no-object = 256 logits), 64-d contrastive space."""
    kw: dict[str, Any] = dict(backbone="resnet101", image_size=(800, 800), hidden_dim=256, nheads=8, enc_layers=6,
                              dec_layers=6, dim_feedforward=2048, dropout=0.1, num_queries=100, num_token_slots=255,
                              text_dim=768, contrastive_dim=64, query_selection=False, role_head=False)
    kw.update(overrides)
    return MdetrModelConfig(**kw)


@dataclass(frozen=True)
class MdetrConfig:
    """Config section ``[mdetr]`` of the grounding stage.

    ``weights``: safetensors file ("" → the shipped ``weights/mdetr_tiny.safetensors``);
    ``text_model``: the language model (``"minilm"`` or a local HF folder) — must match the one
    the weights were trained with; ``min_score``: below this role score a reference counts as
    not in view (:class:`NothingGrounded`); None → the threshold calibrated on validation data
    and stored in the weights' metadata (``min_score``), else 0.3; ``ambiguity_ratio``: a second, non-overlapping
    candidate scoring at least this fraction of the best one (and ≥ ``min_score``) makes the
    reference ambiguous (above 1 nothing is, which analyses use to see every decision);
    ``num_threads``: torch intra-op threads (0 = leave torch's default);
    ``resize``: resize images of another size with the same aspect ratio (else refuse);
    ``aspect_tolerance``: how far (relative) an image's aspect ratio may differ from the
    network input's to be resized; ``color_min_score``: the mention score a candidate whose box
    shows the colour its phrase names needs to take the role
    (:mod:`cell.plugins.grounding.mdetr.attributes`); ``reader_weights``: the instruction
    reader's weights (``cell train reader``; empty = the shipped ones).

    The decision rules after the network (the colour, type, opening and relation checks and the
    box refinement, which use depth where the observation has it; docs/mdetr.md) are the
    grounder's one behaviour, not options.
    """

    weights: str = ""
    reader_weights: str = ""
    text_model: str = "minilm"
    min_score: float | None = None
    ambiguity_ratio: float = 0.75
    num_threads: int = 0
    resize: bool = True
    aspect_tolerance: float = 0.02
    color_min_score: float = 0.02

    def __post_init__(self) -> None:
        from cell.core.errors import ConfigError

        def unit(name: str, v: float) -> None:
            if not 0.0 <= v <= 1.0:
                raise ConfigError(f"[mdetr] {name} must be in [0, 1], got {v!r}")

        if self.min_score is not None:
            unit("min_score", self.min_score)
        if not 0.0 < self.ambiguity_ratio < float("inf"):  # above 1 no rival is ever close enough: the rule is off
            raise ConfigError(f"[mdetr] ambiguity_ratio must be positive and finite, got {self.ambiguity_ratio!r}")
        unit("color_min_score", self.color_min_score)
        if not 0 <= self.num_threads <= 256:
            raise ConfigError(f"[mdetr] num_threads must be 0 (torch's default) to 256, got {self.num_threads!r}")
        if not 0.0 <= self.aspect_tolerance < 1.0:
            raise ConfigError(f"[mdetr] aspect_tolerance must be in [0, 1), got {self.aspect_tolerance!r}")


@dataclass
class TrainConfig:
    """``cell train grounding`` settings (see :mod:`.train`)."""

    data: str = ""
    out: str = ""
    val_data: str = ""
    epochs: float = 10.0
    max_minutes: float = 70.0
    batch_size: int = 16
    lr: float = 3e-4
    weight_decay: float = 1e-4
    warmup_steps: int = 200
    clip_max_norm: float = 0.1
    seed: int = 0
    threads: int = 1
    val_every: int = 500
    val_images: int = 200
    log_every: int = 25
    text_model: str = "minilm"
    eos_coef: float = 0.1
    resume: bool = False
    limit_images: int = 0
    follow: bool = False
    p_negative: float = 0.15
    init: str = ""
    model: MdetrModelConfig = field(default_factory=MdetrModelConfig)
