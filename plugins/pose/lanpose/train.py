"""Two-stage training of LanPose (paper §III-D "Training strategy").

Stage 1 trains the direct 6D pose regression branch (backbone, geometric head, Patch-PnP) on
every cached block ROI with L_geom + L_pose. Stage 2 freezes those modules and trains the
language-integrated pose mapping branch on the base ROIs with L_assembly. Stage 3 (not in the
paper) trains the block-type head on every ROI, the direct branch still frozen. All stages use Adam
with warm-up, a flat phase and a cosine anneal, wall-time or step budgets, periodic validation on
held-out images, checkpoints (safetensors + JSON) every validation and resume.

Several processes (``cell train pose --devices N``, torchrun): see :mod:`cell.core.distributed.ddp`.
Every rank draws the same seeded global batch of ``batch`` rows and trains on its slice under
DistributedDataParallel; rank 0 builds the ROI caches first, validates and writes every file.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, cast

import numpy as np
import structlog
import torch

from cell.core.blocks.vocabulary import BLOCK_TYPES
from cell.core.training import Budget, LoopState, Schedule, TrainLoop
from cell.core.data.actions import ACTIONS
from cell.core.weights import source_commit
from cell.plugins.pose.lanpose.config import ModelConfig, TrainConfig
from cell.plugins.pose.lanpose.geometry import padded_symmetry_rotations, surface_points
from cell.plugins.pose.lanpose.losses import action_loss, geometry_loss, pose_loss, relative_loss, type_loss
from cell.plugins.pose.lanpose.model import LanPose
from cell.plugins.pose.lanpose.rotation import canonical_rotation, ego_to_allo
from cell.plugins.pose.lanpose.translation import site_targets_torch
from cell.plugins.pose.lanpose.weights import load_optimizer, load_state, save_optimizer, save_weights

log = structlog.get_logger(__name__)


@dataclass
class TrainData:
    """Cached arrays + encoded instructions (text B_img×L×D float16, mask B_img×L bool) and
    each image's action (index into ACTIONS, −1 when the annotation has none)."""

    A: dict[str, np.ndarray]
    text: torch.Tensor
    text_mask: torch.Tensor
    action: torch.Tensor | None = None


def encode_instructions(texts: list[str], model: str = "minilm", batch: int = 64) -> tuple[torch.Tensor, torch.Tensor]:
    """Token features of every instruction with the frozen text encoder, padded to the longest:
    (N×L×D float16, N×L bool)."""
    from cell.core.text.encoder import TextEncoder, TextEncoderConfig
    enc = TextEncoder(TextEncoderConfig(model=model))
    feats: list[torch.Tensor] = []
    masks: list[torch.Tensor] = []
    for i in range(0, len(texts), batch):
        tf = enc.encode(list(texts[i:i + batch]))
        feats.append(cast(torch.Tensor, tf.features))  # TokenFeatures holds torch tensors, typed object
        masks.append(cast(torch.Tensor, tf.mask))
    L = max(f.shape[1] for f in feats)
    F_ = torch.zeros(len(texts), L, feats[0].shape[2], dtype=torch.float16)
    M = torch.zeros(len(texts), L, dtype=torch.bool)
    i = 0
    for f, m in zip(feats, masks):
        F_[i:i + len(f), :f.shape[1]] = f.half()
        M[i:i + len(f), :f.shape[1]] = m
        i += len(f)
    return F_, M


def prepare_data(root: Path, cache_dir: Path, mcfg: ModelConfig, tcfg: TrainConfig, *, variants: int,
                 plain_first: bool, text_model: str, max_images: int = 0, seed: int = 0, progress: bool = True) -> TrainData:
    """Build (or reuse) the per-scene ROI caches and instruction encodings of a dataset folder
    (incremental: a grown dataset only processes its new scene folders)."""
    from safetensors.torch import load_file, save_file
    from cell.core.datasets.records import find_split_dirs
    from cell.plugins.pose.lanpose.data import concat_caches, scene_cache
    import hashlib
    params = dict(res=mcfg.input_res, G=mcfg.geo_res, n_regions=mcfg.n_regions, variants=variants,
                  zoom=tcfg.zoom, min_visib_fract=tcfg.min_visib_fract, plain_first=plain_first)
    scenes = find_split_dirs(Path(root))
    parts, texts, actions = [], [], []
    n = 0
    it = scenes
    if progress:
        from tqdm import tqdm
        it = tqdm(scenes, desc="lanpose cache", unit="scene", file=sys.stderr, mininterval=10)
    for sd in it:
        A = scene_cache(sd, Path(cache_dir), seed=seed, **params)
        if not len(A["img_K"]):
            continue
        tkey = hashlib.sha1(f"{Path(sd).resolve()}|{text_model}|{len(A['img_K'])}".encode()).hexdigest()[:16]
        tp = Path(cache_dir) / f"text-{tkey}.safetensors"
        if tp.exists():
            t = load_file(str(tp))
        else:
            f, m = encode_instructions([str(s) for s in A["img_instruction"]], text_model)
            t = {"text": f.contiguous(), "mask": m.contiguous()}
            save_file(t, str(tp))
        parts.append(A)
        texts.append(t)
        amap = {int(im["id"]): im.get("action") for im in json.loads((Path(sd) / "scene_grounding.json").read_text())["images"]}
        actions.append(np.array([ACTIONS.index(amap[int(i)]) if amap.get(int(i)) in ACTIONS else -1
                                 for i in A["img_index"]], np.int64))
        n += len(A["img_K"])
        if max_images and n >= max_images:
            break
    if not parts:
        raise ValueError(f"{root} holds no usable images (each needs an annotated target and base)")
    L = max(t["text"].shape[1] for t in texts)
    text = torch.cat([torch.nn.functional.pad(t["text"], (0, 0, 0, L - t["text"].shape[1])) for t in texts])
    mask = torch.cat([torch.nn.functional.pad(t["mask"], (0, L - t["mask"].shape[1])) for t in texts])
    log.info("lanpose data", scenes=len(parts), images=n)
    return TrainData(concat_caches(parts), text, mask, torch.from_numpy(np.concatenate(actions)))


class Batcher:
    """Turns cached instance / image indices into training tensors."""

    def __init__(self, data: TrainData, mcfg: ModelConfig, pm_points: int) -> None:
        self.d = data
        self.A = data.A
        self.res = mcfg.input_res
        self.assembly_param = mcfg.assembly_param
        pts = np.stack([surface_points(t, pm_points) for t in BLOCK_TYPES])
        self.points = torch.from_numpy(pts).float()  # T×N×3
        self.syms = torch.from_numpy(padded_symmetry_rotations()).float()  # T×K×3×3
        A = self.A
        self.base_variants: list[np.ndarray] = []
        order = np.lexsort((A["variant"], A["image"]))
        img_sorted, role_sorted = A["image"][order], A["role"][order]
        n_img = len(A["img_K"])
        starts = np.searchsorted(img_sorted, np.arange(n_img + 1))
        for i in range(n_img):
            seg = order[starts[i]:starts[i + 1]]
            self.base_variants.append(seg[role_sorted[starts[i]:starts[i + 1]] == 2])

    def instances(self, idx: np.ndarray) -> dict[str, torch.Tensor]:
        """Direct-branch batch of instance indices."""
        A = self.A
        img = A["image"][idx]
        ty = torch.from_numpy(A["type"][idx])
        return {"rgb": torch.from_numpy(A["rgb"][idx]).permute(0, 3, 1, 2).float().div_(255.0),
                "mask": torch.from_numpy(A["mask"][idx]).float(),
                "xyz": torch.from_numpy(A["xyz"][idx].astype(np.float32)).permute(0, 3, 1, 2),
                "region": torch.from_numpy(A["region"][idx].astype(np.int64)),
                "roi": torch.from_numpy(A["roi"][idx]), "R_allo": torch.from_numpy(A["R_allo"][idx]),
                "R": torch.from_numpy(A["R"][idx]), "t": torch.from_numpy(A["t"][idx]),
                "site": torch.from_numpy(A["site"][idx]), "type": ty,
                "K": torch.from_numpy(A["img_K"][img]), "size": torch.from_numpy(A["img_size"][img]),
                "points": self.points[ty], "syms": self.syms[ty]}

    def texts(self, img: np.ndarray) -> dict[str, torch.Tensor]:
        """Instruction batch of image indices: token features, mask (trimmed) and action labels."""
        text, mask = self.d.text[img].float(), self.d.text_mask[img]
        trim = int(mask.any(0).nonzero().max()) + 1
        act = self.d.action[img] if self.d.action is not None else torch.full((len(img),), -1, dtype=torch.long)
        return {"text": text[:, :trim], "text_mask": mask[:, :trim], "action": act}

    def images(self, img: np.ndarray, rng: np.random.Generator | None) -> dict[str, torch.Tensor]:
        """Language-branch batch of image indices: a (random, or the first) base ROI variant,
        the instruction features and the assembly targets."""
        A = self.A
        inst = np.array([bv[rng.integers(len(bv))] if rng is not None else bv[0] for bv in (self.base_variants[i] for i in img)])
        b = self.instances(inst)
        T_asm = torch.from_numpy(A["img_T_asm"][img])
        T_base = torch.from_numpy(A["img_T_base"][img])
        tt = torch.from_numpy(A["img_target_type"][img])
        bt = torch.from_numpy(A["img_base_type"][img])
        R_asm, t_asm = T_asm[:, :3, :3], T_asm[:, :3, 3]
        R_ref = T_base[:, :3, :3]
        if self.assembly_param == "canonical":
            R_ref = canonical_rotation(R_ref, T_base[:, :3, 3], self.syms[bt])
        b.update({"text": self.d.text[img].float(), "text_mask": self.d.text_mask[img],
                  "R_asm": R_asm, "t_asm": t_asm, "R_asm_allo": ego_to_allo(R_asm, t_asm),
                  "site_asm": site_targets_torch(t_asm, b["K"], b["roi"], self.res),
                  "R_rel": R_ref.transpose(1, 2) @ R_asm,
                  "t_rel": (R_ref.transpose(1, 2) @ (t_asm - T_base[:, :3, 3])[:, :, None])[:, :, 0],
                  "base_syms": self.syms[bt],
                  "target_type": tt, "asm_points": self.points[tt], "asm_syms": self.syms[tt]})
        trim = int(b["text_mask"].any(0).nonzero().max()) + 1
        b["text"], b["text_mask"] = b["text"][:, :trim], b["text_mask"][:, :trim]
        return b


def direct_losses(model: LanPose, b: dict[str, torch.Tensor], autocast: Callable[[], Any] | None = None
                  ) -> dict[str, torch.Tensor]:
    """Stage-1 losses of one batch (``autocast``: a context factory for the forward pass,
    whose outputs then go to the losses in float32)."""
    if autocast is None:
        out = model.direct(b["rgb"], b["roi"], b["size"])
    else:
        from cell.core.distributed.ddp import to_float
        with autocast():
            out = to_float(model.direct(b["rgb"], b["roi"], b["size"]))
    L = geometry_loss(out.mask, out.xyz, out.regions, b["mask"], b["xyz"], b["region"])
    L.update(pose_loss(out.rot6d, out.site, b["R_allo"], b["site"], b["points"], b["syms"]))
    return L


def assembly_losses(model: LanPose, b: dict[str, torch.Tensor], autocast: Callable[[], Any] | None = None
                    ) -> dict[str, torch.Tensor]:
    """Stage-2 losses of one batch (direct branch frozen, run without gradients)."""
    if autocast is None:
        with torch.no_grad():
            geo = model.direct(b["rgb"], b["roi"], b["size"]).geo
        r6, o3 = model.assembly(geo, b["text"], b["text_mask"])
    else:
        from cell.core.distributed.ddp import to_float
        with autocast():
            with torch.no_grad():
                geo = model.direct(b["rgb"], b["roi"], b["size"]).geo
            r6, o3 = to_float(model.assembly(geo, b["text"], b["text_mask"]))
    if model.cfg.assembly_param == "absolute":
        return pose_loss(r6, o3, b["R_asm_allo"], b["site_asm"], b["asm_points"], b["asm_syms"])
    return relative_loss(r6, o3, b["R_rel"], b["t_rel"], b["asm_points"], b["asm_syms"])


def type_losses(model: LanPose, b: dict[str, torch.Tensor], autocast: Callable[[], Any] | None = None
                ) -> dict[str, torch.Tensor]:
    """Stage-3 losses: the type head on an instance batch (direct branch frozen, run without
    gradients) and the action head on an instruction batch (``text``, ``text_mask``,
    ``action``; rows labelled −1 are left out)."""
    from contextlib import nullcontext
    from cell.core.distributed.ddp import to_float
    L: dict[str, torch.Tensor] = {}
    with (autocast() if autocast is not None else nullcontext()):
        if model.type_head is not None:
            with torch.no_grad():
                geo = model.direct(b["rgb"], b["roi"], b["size"]).geo
            L.update(type_loss(to_float(model.block_type(geo)), b["type"]))
        if model.action_head is not None and "action" in b:
            keep = b["action"] >= 0
            if bool(keep.any()):
                logits = to_float(model.action(b["text"][keep], b["text_mask"][keep]))
                L.update(action_loss(logits, b["action"][keep]))
    return L


STAGE_LOSSES = {1: direct_losses, 2: assembly_losses, 3: type_losses}


class StageLosses(torch.nn.Module):
    """The losses of one stage as a module's ``forward`` (what DistributedDataParallel wraps:
    it synchronises the gradients of what ``forward`` used)."""

    def __init__(self, model: LanPose, stage: int, autocast: Callable[[], Any] | None = None) -> None:
        super().__init__()
        self.model = model
        self.stage = stage
        self.autocast = autocast

    def forward(self, b: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:  # noqa: D102
        return STAGE_LOSSES[self.stage](self.model, b, self.autocast)


def _plot_curves(csv_path: Path, png: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = list(csv.DictReader(csv_path.open()))
    if not rows:
        return
    present = [s for s in ("1", "2", "3") if any(x["stage"] == s for x in rows)] or ["1"]
    fig, axes = plt.subplots(1, len(present), figsize=(5.5 * len(present), 4), squeeze=False)
    for stage, ax in zip(present, axes[0]):
        r = [x for x in rows if x["stage"] == stage]
        if not r:
            continue
        for key in ("train_loss", "val_loss"):
            pts = [(int(x["step"]), float(x[key])) for x in r if x[key] not in ("", "nan")]
            if pts:
                ax.plot(*zip(*pts), label=key)
        key, label = ("val_type_acc", "val type accuracy %") if stage == "3" else ("val_add_0.1d", "val ADD(-S)-0.1d %")
        acc = [(int(x["step"]), float(x[key])) for x in r if x.get(key) not in (None, "", "nan")]
        if acc:
            ax2 = ax.twinx()
            ax2.plot(*zip(*acc), "g--", label=label)
            ax2.set_ylim(0, 100)
            ax2.legend(loc="upper center")
        ax.set_yscale("log")
        ax.set_title(f"stage {stage}")
        ax.set_xlabel("step")
        ax.legend()
    fig.tight_layout()
    fig.savefig(png, dpi=90)
    plt.close(fig)


def quick_val(model: LanPose, batcher: Batcher, data_idx: np.ndarray, stage: int, batch: int = 64,
              device: torch.device | None = None, val_imgs: np.ndarray | None = None) -> dict[str, float]:
    """Mean loss and ADD(-S)-0.1d (%) on held-out instances (stage 1) or images (stage 2), or
    the type accuracy (%, ``val_type_acc``) on held-out instances (stage 3); ``device``: where
    the model is (batches are moved there, results back to the CPU)."""
    from cell.core.metrics import add_s
    from cell.plugins.pose.lanpose.inference import decode_assembly, decode_direct
    from cell.core.blocks.catalog import get_block
    if len(data_idx) > 400:  # keep periodic validation cheap beside training
        data_idx = data_idx[np.linspace(0, len(data_idx) - 1, 400).astype(int)]
    model.eval()
    losses, ok = [], []
    with torch.no_grad():
        for i in range(0, len(data_idx), batch):
            idx = data_idx[i:i + batch]
            if stage == 3:
                b = batcher.instances(idx)
                if device is not None and device.type != "cpu":
                    from cell.core.distributed.ddp import to_device
                    b = to_device(b, device)
                L = type_losses(model, b)
                if model.type_head is not None:
                    pred = model.block_type(model.direct(b["rgb"], b["roi"], b["size"]).geo).argmax(1)
                    ok += (pred.cpu() == b["type"].cpu()).tolist()
                losses.append(float(sum(L.values())) * len(idx))
                continue
            if stage == 1:
                b = batcher.instances(idx)
                if device is not None and device.type != "cpu":
                    from cell.core.distributed.ddp import to_device
                    b = to_device(b, device)
                L = direct_losses(model, b)
                out = model.direct(b["rgb"], b["roi"], b["size"])
                R, t = decode_direct(out.rot6d, out.site, b["K"], b["roi"], model.cfg.input_res)
                Rg, tg, types = b["R"], b["t"], b["type"]
            else:
                b = batcher.images(idx, None)
                if device is not None and device.type != "cpu":
                    from cell.core.distributed.ddp import to_device
                    b = to_device(b, device)
                L = assembly_losses(model, b)
                out = model.direct(b["rgb"], b["roi"], b["size"])
                Rb, tb = decode_direct(out.rot6d, out.site, b["K"], b["roi"], model.cfg.input_res)
                r6, o3 = model.assembly(out.geo, b["text"], b["text_mask"])
                R, t = decode_assembly(model, r6, o3, b["K"], b["roi"], Rb, tb, b["base_syms"])
                Rg, tg, types = b["R_asm"], b["t_asm"], b["target_type"]
            losses.append(float(sum(L.values())) * len(idx))
            if device is not None and device.type != "cpu":
                R, t, Rg, tg, types = (x.cpu() for x in (R, t, Rg, tg, types))
            for j in range(len(idx)):
                ty = BLOCK_TYPES[int(types[j])]
                e = add_s(R[j].numpy(), t[j].numpy(), Rg[j].numpy(), tg[j].numpy(), ty)
                ok.append(e < 0.1 * get_block(ty).diameter)
    model.train()
    score = 100.0 * float(np.mean(ok)) if ok else float("nan")
    if stage == 3:
        res = {"val_loss": sum(losses) / max(1, len(data_idx)), "val_type_acc": score}
        if model.action_head is not None and val_imgs is not None and len(val_imgs):
            t = batcher.texts(val_imgs)
            keep = t["action"] >= 0
            with torch.no_grad():
                pred = model.action(t["text"][keep].to(device or "cpu"), t["text_mask"][keep].to(device or "cpu")).argmax(1)
            res["val_action_acc"] = 100.0 * float((pred.cpu() == t["action"][keep]).float().mean()) if bool(keep.any()) else float("nan")
        return res
    return {"val_loss": sum(losses) / max(1, len(data_idx)), "val_add_0.1d": score}


def _freeze_direct(model: LanPose) -> None:
    for m in model.direct_modules():
        for p in m.parameters():
            p.requires_grad_(False)
        m.eval()


def train(data_dir: Path, out: Path, *, mcfg: ModelConfig = ModelConfig(), tcfg: TrainConfig = TrainConfig(),
          cache_dir: Path | None = None, text_model: str = "minilm", resume: bool = False, progress: bool = True,
          command: str = "", stages: tuple[int, ...] = (1, 2, 3), init: Path | None = None,
          fresh_language: bool = False, dist: Any = None) -> dict[str, Any]:
    """Train LanPose on a datagen folder and write ``out`` (safetensors), its model card
    (``out`` with ``.md``), the curves (``.csv``, ``.png``) and resumable checkpoints
    (``<out>.ckpt/``). ``init``: start from these weights (e.g. stage 2 only); ``fresh_language``:
    take only the geometry branch and heads from ``init``, the language branch starting from its
    seeded initialisation (so that language-branch variants, Table IV, train from the same
    geometry branch, whatever their layout). ``dist``: this
    process's :class:`~cell.core.distributed.ddp.ProcessInfo` under torchrun (None: one CPU
    process). Stage 3 needs ``mcfg.type_head``. Returns the summary (steps, times, validation
    metrics)."""
    from cell.core.distributed import ddp
    commit = source_commit()  # the code that trains: read now, not when the weights are written
    info = dist if dist is not None else ddp.SINGLE
    main = info.is_main
    if any(s not in (1, 2, 3) for s in stages):
        raise ValueError(f"stages must be among 1, 2, 3, got {stages}")
    if 3 in stages and not (mcfg.type_head or mcfg.action_head):
        raise ValueError("stage 3 trains the type and action heads, but the model config has type_head = False "
                         "and action_head = False")
    dev = torch.device(info.device)
    amp = ddp.Amp(info.device)
    lo, hi = ddp.batch_slice(tcfg.batch, info)
    if info.distributed and tcfg.refresh_every > 0:
        raise ValueError("--refresh-every (a growing dataset) is not supported with several processes")
    torch.manual_seed(tcfg.seed)
    np.random.seed(tcfg.seed)
    if tcfg.threads > 0:
        torch.set_num_threads(tcfg.threads)
    out = Path(out)
    cache_dir = Path(cache_dir) if cache_dir else out.parent / ".lanpose-cache"
    ck = Path(str(out) + ".ckpt")
    ck.mkdir(parents=True, exist_ok=True)
    def load() -> tuple[TrainData, Batcher, dict[str, np.ndarray]]:
        d = prepare_data(Path(data_dir), cache_dir, mcfg, tcfg, variants=tcfg.variants, plain_first=False,
                         text_model=text_model, max_images=tcfg.max_images, seed=tcfg.seed, progress=progress)
        n = len(d.A["img_K"])
        if n < 2:
            raise ValueError(f"{data_dir} yields only {n} usable images; need ≥ 2")
        n_val = min(tcfg.val_images, max(1, n // 10))
        is_tr = d.A["image"] < n - n_val
        split = {"val_imgs": np.arange(n - n_val, n), "train_imgs": np.arange(0, n - n_val),
                 "train_inst": np.nonzero(is_tr)[0], "val_inst": np.nonzero((~is_tr) & (d.A["variant"] == 0))[0]}
        return d, Batcher(d, mcfg, tcfg.pm_points), split

    from cell.core.datasets.records import find_split_dirs
    if info.distributed and not main:
        ddp.barrier(info)  # rank 0 builds the ROI / text caches, the others then read them
    data, batcher, split = load()
    if info.distributed and main:
        ddp.barrier(info)
    n_scenes = len(find_split_dirs(Path(data_dir)))
    rng = np.random.default_rng(tcfg.seed)
    model = LanPose(mcfg)
    if init is not None:
        from safetensors.torch import load_file
        sd = load_file(str(init))
        if fresh_language:
            sd = {k: v for k, v in sd.items() if not k.startswith("language.")}
            sd.update({k: v for k, v in model.state_dict().items() if k.startswith("language.")})
        for head in ("type_head", "action_head"):  # weights from before stage 3: the head starts fresh
            if getattr(mcfg, head) and not any(k.startswith(head + ".") for k in sd):
                sd.update({k: v for k, v in model.state_dict().items() if k.startswith(head + ".")})
        load_state(model, sd, str(init))
    csv_path = out.with_suffix(".csv")
    state: dict[str, Any] = {"stage": stages[0], "step": 0, "elapsed": 0.0, "history": {}}
    if resume and (ck / "model.safetensors").exists():
        from safetensors.torch import load_file
        load_state(model, load_file(str(ck / "model.safetensors")), str(ck / "model.safetensors"))
        state = json.loads((ck / "state.json").read_text())
        log.info("resumed", stage=state["stage"], step=state["step"])
    elif csv_path.exists() and main:
        csv_path.unlink()
    if dev.type != "cpu":
        model.to(dev)
    fcsv, wr = None, None
    if main:
        new_csv = not csv_path.exists()
        fcsv = csv_path.open("a", newline="")
        wr = csv.writer(fcsv)
        if new_csv:
            wr.writerow(["stage", "step", "lr", "train_loss", "val_loss", "val_add_0.1d", "elapsed_s", "val_type_acc",
                         "val_action_acc"])
    summary: dict[str, Any] = {"history": state.get("history", {})}
    t_start = time.time()
    for stage in stages:
        if stage < state["stage"]:
            continue
        budget_min = {1: tcfg.stage1_minutes, 2: tcfg.stage2_minutes, 3: tcfg.stage3_minutes}[stage]
        steps_fixed = {1: tcfg.stage1_steps, 2: tcfg.stage2_steps, 3: tcfg.stage3_steps}[stage]
        if steps_fixed <= 0 and budget_min <= 0:
            log.info("stage skipped: no budget", stage=stage)
            continue
        if stage == 2:
            _freeze_direct(model)
            params = list(model.language.parameters())
        elif stage == 3:
            _freeze_direct(model)
            params = [p for h in (model.type_head, model.action_head) if h is not None for p in h.parameters()]
        else:
            params = [p for m in model.direct_modules() for p in m.parameters()]
        opt = torch.optim.Adam(params, lr=tcfg.lr, weight_decay=tcfg.weight_decay)
        net = None
        if info.distributed or amp.on:
            # stage 1 leaves the language branch unused, stage 2 freezes the direct branch
            net = ddp.wrap_model(StageLosses(model, stage, amp.autocast if amp.on else None), info,
                                 find_unused_parameters=True)
        step, elapsed = 0, 0.0
        if resume and state["stage"] == stage and state["step"] > 0 and (ck / "opt.safetensors").exists():
            saved_stage = json.loads((ck / "opt.json").read_text()).get("stage", stage)
            if int(saved_stage) != stage:
                raise ValueError(f"checkpoint {ck} holds the optimiser of stage {saved_stage}, not of stage {stage} "
                                 "that its state.json says was interrupted")
            load_optimizer(opt, ck / "opt.safetensors")
            step, elapsed = int(state["step"]), float(state["elapsed"])
            rng = np.random.default_rng(tcfg.seed + 1000 * stage + step)
        # budget: a fixed step count, or training time (validations excluded)
        loop = TrainLoop(opt=opt, params=params, budget=Budget(steps=steps_fixed) if steps_fixed > 0 else
                         Budget(minutes=budget_min), schedule=Schedule(tcfg.lr, tcfg.warmup, tcfg.anneal_from),
                         amp=amp, clip=5.0, every=tcfg.val_every, dist=info, desc=f"lanpose stage {stage}",
                         progress_bar=progress)
        run = {"loss": 0.0, "n": 0}

        def step_fn(k: int) -> tuple[Any, dict[str, float]]:
            nonlocal data, batcher, split, n_scenes
            if tcfg.refresh_every > 0 and k > 0 and k % tcfg.refresh_every == 0:
                n_now = len(find_split_dirs(Path(data_dir)))
                if n_now > n_scenes:
                    data, batcher, split = load()
                    log.info("dataset grew", scenes=n_now, images=len(data.A["img_K"]))
                    n_scenes = n_now
            if net is None:
                if stage in (1, 3):
                    b = batcher.instances(rng.choice(split["train_inst"], tcfg.batch))
                    if stage == 3:
                        b.update(batcher.texts(rng.choice(split["train_imgs"], tcfg.batch)))
                else:
                    b = batcher.images(rng.choice(split["train_imgs"], tcfg.batch), rng)
                L = STAGE_LOSSES[stage](model, b)
            else:  # every rank draws the same global batch (same rng use) and takes its slice
                if stage in (1, 3):
                    b = batcher.instances(rng.choice(split["train_inst"], tcfg.batch)[lo:hi])
                    if stage == 3:
                        b.update({k2: v[lo:hi] for k2, v in batcher.texts(rng.choice(split["train_imgs"], tcfg.batch)).items()})
                else:
                    b = batcher.images(rng.choice(split["train_imgs"], tcfg.batch), rng)
                    b = {k2: v[lo:hi] for k2, v in b.items()}
                L = net(ddp.to_device(b, dev) if dev.type != "cpu" else b)
            loss: torch.Tensor = sum(L.values())
            run["loss"] += float(loss.item())
            run["n"] += 1
            return loss, {k2: float(v.item()) for k2, v in L.items()}

        def on_every(st: LoopState) -> None:
            train_loss = ddp.all_reduce_mean(run["loss"] / max(1, run["n"]), info)  # the global batch's loss
            run["loss"], run["n"] = 0.0, 0
            if not main:  # rank 0 validates and writes; mirror quick_val's model.train()
                model.train()
                return
            if wr is None or fcsv is None:
                raise RuntimeError("rank 0 validates without its training log open")
            v = quick_val(model, batcher, split["val_imgs"] if stage == 2 else split["val_inst"], stage,
                          device=dev, val_imgs=split["val_imgs"])
            wr.writerow([stage, st.step, f"{st.lr:.3g}", f"{train_loss:.5f}", f"{v['val_loss']:.5f}",
                         f"{v.get('val_add_0.1d', float('nan')):.2f}", f"{st.elapsed_s:.0f}",
                         f"{v['val_type_acc']:.2f}" if "val_type_acc" in v else "",
                         f"{v['val_action_acc']:.2f}" if "val_action_acc" in v else ""])
            fcsv.flush()
            summary["history"][f"stage{stage}"] = {"step": st.step, **v}
            log.info("validation", stage=stage, step=st.step, **{k2: round(x, 4) for k2, x in v.items()})
            state.update({"stage": stage, "step": st.step, "elapsed": st.elapsed_s, "history": summary["history"]})
            save_weights(model, ck / "model.safetensors", mcfg)
            save_optimizer(opt, ck / "opt.safetensors", {"stage": stage, "step": st.step})
            (ck / "state.json").write_text(json.dumps(state))
            try:
                _plot_curves(csv_path, out.with_suffix(".png"))
            except Exception as exc:  # plotting must never kill a long run
                log.warning("plot failed", error=str(exc))

        end = loop.run(step_fn, on_every=on_every, start_step=step, start_elapsed=elapsed)
        step = end.step
        net = None  # noqa: F841 - frees the stage's wrapper before the next stage
        summary[f"stage{stage}_steps"] = step
        summary[f"stage{stage}_minutes"] = round(end.elapsed_s / 60, 1)  # training time, validations excluded
        state.update({"stage": stage + 1, "step": 0, "elapsed": 0.0})
        if main:
            (ck / "state.json").write_text(json.dumps(state))
    if not main:
        return summary
    if fcsv is not None:  # rank 0 opened it above
        fcsv.close()
    summary.update({"images": int(len(data.A["img_K"])), "val_images": int(len(split["val_imgs"])),
                    "train_instances": int(len(split["train_inst"])),
                    "wall_minutes": round((time.time() - t_start) / 60, 1)})
    summary["commit"] = commit
    meta = {"data": str(data_dir), "seed": tcfg.seed, "command": command, "commit": commit,
            "train_config": json.dumps(dataclasses.asdict(tcfg)), "summary": json.dumps(summary)}
    save_weights(model, out, mcfg, meta)
    return summary
