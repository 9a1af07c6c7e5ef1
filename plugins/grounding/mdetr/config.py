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
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})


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
    reference ambiguous; ``num_threads``: torch intra-op threads (0 = leave torch's default);
    ``resize``: resize images of another size with the same aspect ratio (else refuse);
    ``verify_color``: re-rank each role's candidates by the colour its phrase names
    (:mod:`cell.plugins.grounding.mdetr.attributes`; False = MDETR's ranking alone): a colour no
    candidate shows is refused as not in view, and a candidate showing it is grounded down to
    the role score ``color_min_score``; ``refine_boxes``: tighten the chosen boxes around the
    blocks they cover with the observation's depth image (:func:`cell.core.depth.segment.refine_box`;
    RGB-D, not in MDETR; without depth the network's boxes are kept); ``verify_type``: with depth,
    a candidate satisfies its role only if its measured size fits the block type its phrase names
    (ranks the joint decision and filters rivals, never refuses; needs ``verify_color``);
    ``verify_relation``: with depth, a candidate satisfies a phrase with a spatial relation ("the
    cube left of the red bar") only if a candidate matching the anchor lies on that side of it;
    ``decode_spans``: the target and base phrases are the pair of whole mentions the role tagger
    finds most likely (:mod:`cell.plugins.grounding.mdetr.spans`; False = the tagger's per-token
    argmax); ``cue_weight``: the decoding's bonus (nats) for a mention right after the action's
    preposition (base) or verb (target); 0 = the tagger alone; ``color_on_block``: with depth,
    the colour check reads the pixels of the candidate's block (those standing out of the table)
    instead of its whole box, whose corners show the table around a slanted block (False = the
    box); ``decided_anchors``: with ``verify_relation``, an anchor whose measured size fits the
    anchor phrase's type outranks those whose fit is undecidable
    (:func:`~cell.plugins.grounding.mdetr.attributes.verify_colors`); ``verify_openings``: a
    type fit also reads the opening in the block's top, which tells hole blocks, slot blocks and
    cubes apart (:func:`cell.core.blocks.identify.size_fits_type`; False = sizes only);
    ``blocks_only``: with depth and ``verify_type``, a candidate in whose box no block stands out
    of the table satisfies no role, whatever its phrase names (False = only phrases naming a type
    demand a block); ``relation_on_measured``: with ``verify_relation``, a referent whose depth
    pixels do not measure as one block (piled or touching blocks, whose centre is not the
    block's) leaves its relation undecided (False = its region's centre is used);
    ``unique_anchors``: with ``verify_relation``, where several candidates may be a relation's
    anchor, only those under which exactly one block of the referent's description lies on the
    named side are kept, as a referring expression names its referent uniquely (False = any
    anchor); ``join_occluded``: with depth, a part of a block beyond something standing in front
    of it joins the block's pixels (:class:`cell.core.depth.segment.BoxRefineConfig`; False = only
    parts lying almost wholly inside the box); ``maximal_mentions``: with ``decode_spans``,
    pairs of phrases that can be the instruction's two arguments are preferred: every mention
    overlaps one of them, and neither is nested in a longer mention that leaves the other out (a
    relation's anchor); where no pair qualifies the tagger decides as before
    (:func:`~cell.plugins.grounding.mdetr.spans.decode_roles`). ``reader_weights``: the
    instruction reader's weights (``cell train reader``; empty = the shipped ones).
    """

    weights: str = ""
    reader_weights: str = ""
    text_model: str = "minilm"
    min_score: float | None = None
    ambiguity_ratio: float = 0.75
    num_threads: int = 0
    resize: bool = True
    aspect_tolerance: float = 0.02
    verify_color: bool = True
    color_min_score: float = 0.02
    refine_boxes: bool = True
    verify_type: bool = True
    verify_relation: bool = True
    decode_spans: bool = True
    cue_weight: float = 50.0
    color_on_block: bool = True
    decided_anchors: bool = True
    verify_openings: bool = True
    blocks_only: bool = True
    relation_on_measured: bool = True
    unique_anchors: bool = True
    join_occluded: bool = True
    maximal_mentions: bool = True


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
