"""Weights I/O: the plugin's own safetensors files, and published MDETR checkpoints.

Own format: one ``.safetensors`` file, the model's ``state_dict`` (float32) with metadata
``format`` = ``cell-mdetr/1``, ``model_config`` (JSON of :class:`MdetrModelConfig`),
``text_model`` and free-form training facts. Never pickles.

Published checkpoints (ashkamath/mdetr, ``{"model": state_dict, ...}`` ``.pth`` files, e.g.
``pretrained_resnet101_checkpoint.pth`` or ``pretrained_EB3_checkpoint.pth``) load into
:func:`~cell.plugins.grounding.mdetr.config.full_size_config` by renaming prefixes
(:data:`PUBLISHED_PREFIXES`). They are read with ``torch.load(weights_only=True)`` (tensors
only, no code). RoBERTa's weights (``transformer.text_encoder.*``) are returned separately: they
belong to the language model (save them with ``RobertaModel.from_pretrained(…, state_dict=…)``
into a folder and point ``text_model`` at it). EfficientNet trunks are timm models; their
parameters are returned unmapped as ``backbone_state`` for ``timm.create_model(…,
features_only=True)`` (timm is not a dependency). Nothing is downloaded.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import structlog
import torch

from cell.core.errors import ConfigError, WeightsError
from cell.core.weights import DIGEST_KEY, tensor_digest, verify_tensors
from cell.plugins.grounding.mdetr.config import MdetrModelConfig, full_size_config

log = structlog.get_logger(__name__)

FORMAT = "cell-mdetr/1"

PUBLISHED_PREFIXES: tuple[tuple[str, str], ...] = (
    ("backbone.0.body.", "backbone."),
    ("input_proj.", "input_proj."),
    ("query_embed.", "query_embed."),
    ("transformer.encoder.layers.", "encoder.layers."),
    ("transformer.decoder.layers.", "decoder.layers."),
    ("transformer.decoder.norm.", "decoder.norm."),
    ("transformer.resizer.", "resizer."),
    ("class_embed.", "class_embed."),
    ("bbox_embed.", "bbox_embed."),
    ("contrastive_align_projection_image.", "contrastive_align_projection_image."),
    ("contrastive_align_projection_text.", "contrastive_align_projection_text."),
)
"""Published name prefix → this plugin's prefix."""

TEXT_ENCODER_PREFIX = "transformer.text_encoder."
IGNORED_PREFIXES = ("transformer.CLS.", "contrastive_projection_image.", "contrastive_projection_text.",
                    "isfinal_embed.", "qa_embed.", "answer_", "backbone.0.body.fc.")
"""Heads of other MDETR tasks (global contrastive, CLEVR QA, is-final) that this plugin has no use for."""


# -- own format ---------------------------------------------------------------------------------
def save_weights(path: str | Path, model: torch.nn.Module, cfg: MdetrModelConfig, text_model: str,
                 extra: dict[str, Any] | None = None) -> Path:
    """Write ``model``'s weights and config to ``path`` (atomic rename)."""
    from safetensors.torch import save_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sd = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    meta = {"format": FORMAT, "model_config": json.dumps(cfg.to_dict()), "text_model": text_model}
    for k, v in (extra or {}).items():
        meta[k] = v if isinstance(v, str) else json.dumps(v)
    meta[DIGEST_KEY] = tensor_digest(sd)
    tmp = path.with_suffix(path.suffix + ".tmp")
    save_file(sd, str(tmp), metadata=meta)
    tmp.replace(path)
    return path


def read_metadata(path: str | Path) -> dict[str, str]:
    """The metadata of a safetensors file."""
    from safetensors import safe_open

    with safe_open(str(path), framework="pt") as f:
        return dict(f.metadata() or {})


def load_weights(path: str | Path) -> tuple[torch.nn.Module, MdetrModelConfig, dict[str, str]]:
    """Build the model described by ``path``'s metadata and load its weights (eval mode).
    Raises :class:`WeightsError` for a missing, unreadable or corrupt file (content digest,
    finite values, :mod:`cell.core.weights`) or one that does not fit its model config."""
    from safetensors.torch import load_file

    from cell.plugins.grounding.mdetr.model import MDETR

    path = Path(path)
    if not path.is_file():
        raise WeightsError(f"mdetr weights {path} not found (train some with `cell train grounding`)")
    try:
        meta = read_metadata(path)
        sd = load_file(str(path))
    except Exception as exc:  # noqa: BLE001 - whatever safetensors raises for a damaged file
        raise WeightsError(f"mdetr weights {path} cannot be read as safetensors: {exc}") from None
    if meta.get("format") != FORMAT:
        raise WeightsError(f"{path} is not a cell mdetr weights file (format {meta.get('format')!r})")
    verify_tensors(sd, meta, path)
    cfg = MdetrModelConfig.from_dict(json.loads(meta["model_config"]))
    model = MDETR(cfg)
    try:
        model.load_state_dict(sd)
    except RuntimeError as exc:
        raise WeightsError(f"mdetr weights {path} do not fit the model config in its metadata: {exc}") from None
    model.eval()
    return model, cfg, meta


# -- published checkpoints ----------------------------------------------------------------------
@dataclass
class PublishedMapping:
    """Result of :func:`map_published_state_dict`: ``model_state`` in this plugin's names,
    ``text_encoder_state`` (RoBERTa, prefix stripped), ``backbone_state`` (unmapped timm
    EfficientNet trunk, when the checkpoint has one), ``backbone_kind`` and ``ignored`` keys."""

    model_state: dict[str, torch.Tensor] = field(default_factory=dict)
    text_encoder_state: dict[str, torch.Tensor] = field(default_factory=dict)
    backbone_state: dict[str, torch.Tensor] = field(default_factory=dict)
    backbone_kind: str = "resnet"
    ignored: list[str] = field(default_factory=list)


def map_published_state_dict(sd: dict[str, torch.Tensor]) -> PublishedMapping:
    """Rename a published MDETR ``state_dict``."""
    out = PublishedMapping()
    if any(k.startswith("backbone.0.body.conv_stem.") or k.startswith("backbone.0.body.blocks.") for k in sd):
        out.backbone_kind = "efficientnet"
    for k, v in sd.items():
        if k.startswith(TEXT_ENCODER_PREFIX):
            out.text_encoder_state[k[len(TEXT_ENCODER_PREFIX):]] = v
            continue
        if out.backbone_kind == "efficientnet" and k.startswith("backbone.0.body."):
            out.backbone_state[k[len("backbone.0.body."):]] = v
            continue
        if k.startswith(IGNORED_PREFIXES):
            out.ignored.append(k)
            continue
        for src, dst in PUBLISHED_PREFIXES:
            if k.startswith(src):
                out.model_state[dst + k[len(src):]] = v
                break
        else:
            out.ignored.append(k)
    return out


def to_published_layout(model_state: dict[str, torch.Tensor],
                        text_encoder_state: dict[str, torch.Tensor] | None = None) -> dict[str, torch.Tensor]:
    """Inverse of :func:`map_published_state_dict` for a ResNet model (used by the tests to
    write a checkpoint in the published layout)."""
    out: dict[str, torch.Tensor] = {}
    for k, v in model_state.items():
        for src, dst in PUBLISHED_PREFIXES:
            if k.startswith(dst):
                out[src + k[len(dst):]] = v
                break
    for k, v in (text_encoder_state or {}).items():
        out[TEXT_ENCODER_PREFIX + k] = v
    return out


def read_published(path: str | Path) -> dict[str, torch.Tensor]:
    """The state dict of a published checkpoint (``.pth`` read tensors-only, or ``.safetensors``)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"checkpoint {path} not found (nothing is downloaded; get it from the MDETR release)")
    if path.suffix == ".safetensors":
        from safetensors.torch import load_file
        return load_file(str(path))
    obj = torch.load(str(path), map_location="cpu", weights_only=True)
    if isinstance(obj, dict) and "model" in obj and isinstance(obj["model"], dict):
        obj = obj["model"]
    if not isinstance(obj, dict):
        raise ConfigError(f"{path} holds no state dict")
    return obj


def load_published(path: str | Path, cfg: MdetrModelConfig | None = None, *, strict: bool = True
                   ) -> tuple[torch.nn.Module, PublishedMapping]:
    """Build the full-size model (``cfg`` defaults to :func:`full_size_config`; ``num_queries``
    and ``num_token_slots`` are taken from the checkpoint) and load a published checkpoint.
    With ``strict``, every model parameter must be present in the checkpoint."""
    from cell.plugins.grounding.mdetr.model import MDETR

    mapping = map_published_state_dict(read_published(path))
    st = mapping.model_state
    over: dict[str, Any] = {}
    if "query_embed.weight" in st:
        over["num_queries"] = int(st["query_embed.weight"].shape[0])
    if "class_embed.weight" in st:
        over["num_token_slots"] = int(st["class_embed.weight"].shape[0]) - 1
    if "resizer.fc.weight" in st:
        over["text_dim"] = int(st["resizer.fc.weight"].shape[1])
    if cfg is None:
        cfg = full_size_config(**over)
    if mapping.backbone_kind == "efficientnet":
        raise ConfigError("EfficientNet MDETR checkpoints: the transformer and heads map (see "
                          "map_published_state_dict), but the trunk is a timm model; build it with timm "
                          "and load PublishedMapping.backbone_state (timm is not installed here)")
    model = MDETR(cfg)
    missing, unexpected = model.load_state_dict(st, strict=False)
    if strict and (missing or unexpected):
        raise ConfigError(f"checkpoint does not fit the full-size layout: missing {missing[:8]}, "
                          f"unexpected {unexpected[:8]}")
    log.info("published MDETR checkpoint loaded", path=str(path), params=len(st), ignored=len(mapping.ignored))
    return model, mapping
