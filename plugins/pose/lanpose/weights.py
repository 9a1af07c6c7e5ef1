"""Saving and loading LanPose weights and training state as safetensors (never pickles).

A weights file holds the model's state dict and, in its metadata, ``format`` =
:data:`FORMAT` and ``model_config`` (JSON of :class:`ModelConfig`), plus free-form provenance.
Optimizer state for resuming is a second safetensors file (``opt.<param index>.<key>``) with a
JSON sidecar for scalars.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from cell.core.errors import ConfigError, WeightsError  # noqa: F401 - WeightsError is raised here and re-exported
from cell.core.weights import DIGEST_KEY, tensor_digest, verify_tensors
from cell.plugins.pose.lanpose.config import ModelConfig

FORMAT = "lanpose/1"


def save_weights(model: torch.nn.Module, path: Path, cfg: ModelConfig, meta: dict[str, Any] | None = None) -> Path:
    """Write the model's weights (contiguous CPU tensors) with the config in the metadata."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    md = {"format": FORMAT, "model_config": json.dumps(cfg.to_dict())}
    md.update({k: (v if isinstance(v, str) else json.dumps(v)) for k, v in (meta or {}).items()})
    sd = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    md[DIGEST_KEY] = tensor_digest(sd)
    tmp = path.with_name(path.name + ".tmp")
    save_file(sd, str(tmp), metadata=md)
    tmp.replace(path)
    return path


def read_metadata(path: Path) -> dict[str, str]:
    """The metadata of a weights file; :class:`WeightsError` naming the problem otherwise."""
    from safetensors import safe_open
    path = Path(path)
    if not path.is_file():
        raise WeightsError(f"LanPose weights file {path} does not exist")
    try:
        with safe_open(str(path), framework="pt") as f:
            md = f.metadata() or {}
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise WeightsError(f"LanPose weights file {path} is not a readable safetensors file ({exc})") from exc
    if md.get("format") != FORMAT:
        raise WeightsError(f"{path} is not a LanPose weights file (format {md.get('format')!r}, expected {FORMAT!r})")
    return md


def load_model(path: Path) -> tuple[torch.nn.Module, dict[str, str]]:
    """Build the model from a weights file's config and load its weights (eval mode).
    Raises :class:`WeightsError` for a missing, corrupt or mismatched file."""
    from cell.plugins.pose.lanpose.model import LanPose
    md = read_metadata(path)
    try:
        cfg = ModelConfig.from_dict(json.loads(md["model_config"]))
    except (KeyError, json.JSONDecodeError, ConfigError, TypeError) as exc:
        raise WeightsError(f"{path} has no valid model_config in its metadata ({exc})") from exc
    model = LanPose(cfg)
    try:
        sd = load_file(str(path))
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise WeightsError(f"LanPose weights file {path} is corrupt ({exc})") from exc
    verify_tensors(sd, md, path)
    load_state(model, sd, str(path))
    model.eval()
    return model, md


def load_state(model: torch.nn.Module, sd: dict[str, torch.Tensor], name: str) -> None:
    """Strict load with a readable :class:`WeightsError` on missing / unexpected / mis-shaped keys."""
    own = model.state_dict()
    missing = sorted(set(own) - set(sd))
    unexpected = sorted(set(sd) - set(own))
    shapes = [k for k in own if k in sd and tuple(own[k].shape) != tuple(sd[k].shape)]
    if missing or unexpected or shapes:
        parts = []
        if missing:
            parts.append(f"missing {len(missing)} tensors (e.g. {missing[0]})")
        if unexpected:
            parts.append(f"{len(unexpected)} unexpected tensors (e.g. {unexpected[0]})")
        if shapes:
            k = shapes[0]
            parts.append(f"{len(shapes)} shape mismatches (e.g. {k}: file {tuple(sd[k].shape)} vs model {tuple(own[k].shape)})")
        raise WeightsError(f"weights {name} do not match the LanPose model: " + "; ".join(parts))
    model.load_state_dict(sd)


def save_optimizer(opt: torch.optim.Optimizer, path: Path, extra: dict[str, Any]) -> None:
    """Adam state as safetensors (``opt.<i>.<key>``) + JSON sidecar (steps, lr, ``extra``)."""
    path = Path(path)
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, Any] = {"param_groups": [{k: v for k, v in g.items() if k != "params"} for g in opt.param_groups],
                               "state_scalars": {}, **extra}
    for i, st in opt.state_dict()["state"].items():
        for k, v in st.items():
            if torch.is_tensor(v) and v.ndim > 0:
                tensors[f"opt.{i}.{k}"] = v.detach().cpu().contiguous()
            else:
                scalars["state_scalars"][f"{i}.{k}"] = float(v)
    save_file(tensors or {"_empty": torch.zeros(1)}, str(path.with_suffix(".tmp")))
    path.with_suffix(".tmp").replace(path)
    path.with_suffix(".json").write_text(json.dumps(scalars, indent=1))


def load_optimizer(opt: torch.optim.Optimizer, path: Path) -> dict[str, Any]:
    """Restore :func:`save_optimizer` output into ``opt``; returns the JSON sidecar."""
    path = Path(path)
    tensors = load_file(str(path))
    scalars = json.loads(path.with_suffix(".json").read_text())
    state: dict[int, dict[str, Any]] = {}
    for k, v in tensors.items():
        if k == "_empty":
            continue
        _, i, key = k.split(".", 2)
        state.setdefault(int(i), {})[key] = v
    for k, v in scalars["state_scalars"].items():
        i, key = k.split(".", 1)
        state.setdefault(int(i), {})[key] = torch.tensor(v)
    sd = opt.state_dict()
    sd["state"] = state
    for g, saved in zip(sd["param_groups"], scalars["param_groups"]):
        g.update({k: v for k, v in saved.items() if k in g})
    opt.load_state_dict(sd)
    return scalars
