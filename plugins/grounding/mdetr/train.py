"""``cell train grounding``: train the MDETR grounding network on ``cell datagen`` data.

Reproducible (seeded model init and batch order; batch order is a function of (seed, epoch),
so a resumed run sees the same batches), time-bounded (the cosine schedule runs on
max(step / total steps, elapsed / ``max_minutes``)), resumable (``--resume`` reads
``OUT.state.safetensors``: weights, AdamW moments, step, elapsed time), with periodic
validation, training curves (``OUT.curves.csv`` / ``.png``), the best-validation weights in
``OUT`` (safetensors), the final Table I in ``OUT.metrics.json`` and a model card
``MODEL_CARD.md`` beside ``OUT``. Single-threaded by default (``--threads``).

Several processes (``--devices N``, torchrun; :mod:`cell.core.distributed.ddp`): every rank
draws the same global batch of ``batch_size`` images and trains on its slice under
DistributedDataParallel, with batch norm over the global batch
(:func:`~cell.core.distributed.ddp.sync_batchnorm`); the elapsed time that drives the schedule
and the budget is rank 0's; rank 0 alone validates and writes every file.
"""

from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import structlog

from cell.plugins.grounding.mdetr.config import TrainConfig
from cell.core.weights import source_commit

log = structlog.get_logger(__name__)


def _data_seed(spec: str) -> Any:
    """The split seeds of the data folder(s) (comma-separated: a list, one per folder)."""
    from cell.core.datasets.examples import data_roots

    seeds: list[dict[str, Any] | None] = []
    for root in data_roots(spec):
        try:
            d = json.loads((Path(root) / "dataset.json").read_text())
            seeds.append({k: v.get("seed") for k, v in d.get("splits", {}).items()})
        except Exception:  # noqa: BLE001
            seeds.append(None)
    return seeds[0] if len(seeds) == 1 else seeds


def _state_path(out: Path) -> Path:
    return out.with_name(out.stem + ".state.safetensors")


def _save_state(path: Path, model: Any, opt: Any, step: int, elapsed: float, best: float) -> None:
    from safetensors.torch import save_file

    tensors = {f"model.{k}": v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    names = {id(p): n for n, p in model.named_parameters()}
    for group in opt.param_groups:
        for p in group["params"]:
            st = opt.state.get(p)
            if st:
                n = names[id(p)]
                tensors[f"opt.exp_avg.{n}"] = st["exp_avg"].cpu().contiguous()
                tensors[f"opt.exp_avg_sq.{n}"] = st["exp_avg_sq"].cpu().contiguous()
    meta = {"step": str(step), "elapsed": repr(elapsed), "best": repr(best),
            "opt_step": str(int(max((float(s["step"]) for s in opt.state.values()), default=0)))}
    tmp = path.with_suffix(".tmp")
    save_file(tensors, str(tmp), metadata=meta)
    tmp.replace(path)


def _load_state(path: Path, model: Any, opt: Any) -> tuple[int, float, float]:
    import torch
    from safetensors import safe_open
    from safetensors.torch import load_file

    with safe_open(str(path), framework="pt") as f:
        meta = f.metadata()
    t = load_file(str(path))
    model.load_state_dict({k[6:]: v for k, v in t.items() if k.startswith("model.")})
    opt_step = float(meta.get("opt_step", meta["step"]))
    for n, p in model.named_parameters():
        if f"opt.exp_avg.{n}" in t:
            opt.state[p] = {"step": torch.tensor(opt_step), "exp_avg": t[f"opt.exp_avg.{n}"].to(p.device),
                            "exp_avg_sq": t[f"opt.exp_avg_sq.{n}"].to(p.device)}
    return int(meta["step"]), float(meta["elapsed"]), float(meta["best"])


def _plot(csv_path: Path, png_path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = list(csv.DictReader(csv_path.open()))
    if not rows:
        return
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    tr = [r for r in rows if r["kind"] == "train"]
    va = [r for r in rows if r["kind"] == "val"]
    for key in ("loss", "loss_ce", "loss_bbox", "loss_giou", "loss_contrastive_align", "loss_enc", "loss_role"):
        xs = [int(r["step"]) for r in tr if r.get(key)]
        ys = [float(r[key]) for r in tr if r.get(key)]
        if xs:
            ax[0].plot(xs, ys, label=key)
    ax[0].set_yscale("log")
    ax[0].set_xlabel("step")
    ax[0].legend(fontsize=7)
    ax[0].set_title("training losses (last decoder layer)")
    for key in ("AP", "AP50", "AP75", "p_at_1_target", "p_at_1_base"):
        xs = [int(r["step"]) for r in va if r.get(key)]
        ys = [float(r[key]) for r in va if r.get(key)]
        if xs:
            ax[1].plot(xs, ys, marker="o", label=key)
    ax[1].set_ylim(0, 1)
    ax[1].set_xlabel("step")
    ax[1].legend(fontsize=7)
    ax[1].set_title("validation")
    fig.tight_layout()
    fig.savefig(png_path, dpi=90)
    plt.close(fig)


CSV_FIELDS = ["kind", "step", "epoch", "elapsed_s", "lr", "loss", "loss_ce", "loss_bbox", "loss_giou",
              "loss_contrastive_align", "loss_enc", "loss_role", "AP", "AP50", "AP75", "p_at_1_target",
              "p_at_1_base"]


def write_model_card(path: Path, cfg: TrainConfig, info: dict[str, Any]) -> None:
    """Write the model card (markdown) with the training facts and measured metrics."""
    m = info.get("final_metrics") or {}
    paper = {"AP": 0.794, "AP50": 0.990, "AP75": 0.930}

    def f(v: Any) -> str:
        return f"{v:.3f}" if isinstance(v, (int, float)) else "—"

    lines = [
        "# mdetr grounding weights — model card", "",
        f"- file: `{info['weights']}` ({info['size_mb']:.1f} MB, safetensors, {info['params']:,} parameters)",
        f"- architecture: MDETR (tiny): {info['model_config']}",
        f"- language model (frozen): `{cfg.text_model}`",
        f"- training data: `{cfg.data}` (dataset seeds {info['data_seed']}), {info['n_train']} images",
        f"- validation data: `{cfg.val_data}` (dataset seeds {info['val_seed']}), {info['n_val']} images",
        f"- command: `{info['command']}`",
        f"- commit: `{info['commit']}`",
        f"- training: {info['steps']} steps × batch {cfg.batch_size} ({info['epochs']:.2f} epochs), "
        f"{info['elapsed_min']:.1f} min on {cfg.threads} CPU thread(s), seed {cfg.seed}, lr {cfg.lr}, "
        f"AdamW wd {cfg.weight_decay}, clip {cfg.clip_max_norm}, eos_coef {cfg.eos_coef}",
        f"- best validation (subset of {cfg.val_images}) at step {info.get('best_step')}: mean precision@1 "
        f"{f(info.get('best'))}", "",
        "## Table I on the validation split (all images)", "",
        "| | AP | AP50 | AP75 | P@1 target | P@1 base |", "|---|---|---|---|---|---|",
        f"| this model | {f(m.get('AP'))} | {f(m.get('AP50'))} | {f(m.get('AP75'))} | "
        f"{f(m.get('p_at_1_target'))} | {f(m.get('p_at_1_base'))} |",
        f"| paper (ResNet-101 MDETR, fine-tuned) | {paper['AP']:.3f} | {paper['AP50']:.3f} | {paper['AP75']:.3f} | — | — |",
        "", "Evaluation protocol: `cell eval grounding` (docs/mdetr.md).", "",
    ]
    extra = info.get("card_extra")
    if extra:
        lines += [extra, ""]
    path.write_text("\n".join(lines))


def train(cfg: TrainConfig, dist: Any = None) -> dict[str, Any]:
    """Train; returns a summary dict (paths, steps, final metrics). ``dist``: this process's
    :class:`~cell.core.distributed.ddp.ProcessInfo` under torchrun (None: one CPU process)."""
    import torch

    from cell.core.distributed import ddp
    from cell.core.training import Budget, LoopState, Schedule, TrainLoop

    from cell.core.text.encoder import TextEncoder, TextEncoderConfig
    from cell.plugins.grounding.mdetr.checkpoint import save_weights
    from cell.plugins.grounding.mdetr.data import GroundingData
    from cell.core.datasets.examples import load_examples, load_examples_from
    from cell.plugins.grounding.mdetr.eval import evaluate_model
    from cell.plugins.grounding.mdetr.losses import SetCriterion
    from cell.plugins.grounding.mdetr.model import MDETR, count_parameters

    commit = source_commit()  # the code that trains: read now, not when the card is written
    proc = dist if dist is not None else ddp.SINGLE
    main = proc.is_main
    dev = torch.device(proc.device)
    amp = ddp.Amp(proc.device)
    lo, hi = ddp.batch_slice(cfg.batch_size, proc)
    if proc.distributed and cfg.follow:
        raise ValueError("--follow (a growing dataset) is not supported with several processes")
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    out = Path(cfg.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    mcfg = cfg.model
    init_state = None
    if cfg.init:  # fine-tune: the architecture is the init file's, not the command line's
        from cell.plugins.grounding.mdetr.checkpoint import load_weights
        init_model, mcfg, _ = load_weights(cfg.init)
        init_state = init_model.state_dict()
        del init_model
        log.info("initialised from weights", path=cfg.init)
    t_load = time.time()
    encoder = TextEncoder(TextEncoderConfig(model=cfg.text_model, max_tokens=mcfg.num_token_slots)).load()
    if encoder.dim != mcfg.text_dim:
        from dataclasses import replace
        mcfg = replace(mcfg, text_dim=encoder.dim)
    train_ex = load_examples_from(cfg.data, limit=cfg.limit_images)
    train_data = GroundingData(train_ex, mcfg.image_size, encoder, mcfg.num_token_slots)
    val_data = None

    def try_load_val() -> None:
        nonlocal val_data
        if val_data is None and cfg.val_data:
            try:
                val_data = GroundingData(load_examples(cfg.val_data), mcfg.image_size, encoder, mcfg.num_token_slots)
            except Exception as exc:  # noqa: BLE001 - not generated yet (with --follow)
                if not cfg.follow:
                    raise
                log.warning("validation data not available yet", error=str(exc))

    if main:  # only rank 0 validates
        try_load_val()
    log.info("data loaded", train=len(train_data), val=len(val_data) if val_data else 0,
             seconds=round(time.time() - t_load, 1))

    model = MDETR(mcfg)
    if init_state is not None:
        model.load_state_dict(init_state)
    model = ddp.sync_batchnorm(model, proc)  # statistics over the global batch, as one process
    if dev.type != "cpu":
        model.to(dev)
    model.train()
    crit = SetCriterion(eos_coef=cfg.eos_coef, temperature=mcfg.temperature)
    decay: list[torch.nn.Parameter] = []
    no_decay: list[torch.nn.Parameter] = []
    for n, p in model.named_parameters():
        (no_decay if p.dim() <= 1 else decay).append(p)
    opt = torch.optim.AdamW([{"params": decay, "weight_decay": cfg.weight_decay},
                             {"params": no_decay, "weight_decay": 0.0}], lr=cfg.lr)
    N = len(train_data)
    steps_per_epoch = max(N // cfg.batch_size, 1)
    total_steps = max(int(cfg.epochs * steps_per_epoch), 1)
    step, elapsed, best, best_step = 0, 0.0, -1.0, None
    state = _state_path(out)
    csv_path = out.with_name(out.stem + ".curves.csv")
    png_path = out.with_name(out.stem + ".curves.png")
    if cfg.resume and state.exists():
        step, elapsed, best = _load_state(state, model, opt)
        log.info("resumed", step=step, elapsed_min=round(elapsed / 60, 1), best=best)
    elif csv_path.exists() and main:
        csv_path.unlink()
    fcsv: Any = None
    writer: Any = None
    if main:
        new_csv = not csv_path.exists()
        fcsv = csv_path.open("a", newline="")
        writer = csv.DictWriter(fcsv, fieldnames=CSV_FIELDS)
        if new_csv:
            writer.writeheader()
    net = ddp.wrap_model(model, proc, find_unused_parameters=True)
    val_idx = None
    if val_data is not None:
        rng = np.random.default_rng(12345)
        val_idx = sorted(rng.choice(len(val_data), size=min(cfg.val_images, len(val_data)), replace=False).tolist())

    def validate() -> float:
        nonlocal best, best_step, val_idx
        try_load_val()
        if val_data is not None and val_idx is None:
            rng = np.random.default_rng(12345)
            val_idx = sorted(rng.choice(len(val_data), size=min(cfg.val_images, len(val_data)),
                                        replace=False).tolist())
        if val_data is None:
            save_weights(out, model, mcfg, cfg.text_model, {"step": step})
            return 0.0
        m = evaluate_model(cpu_model(), val_data, val_idx)
        score = 0.5 * (m["p_at_1_target"] + m["p_at_1_base"]) + 0.1 * m["AP"]
        writer.writerow({"kind": "val", "step": step, "epoch": f"{step / steps_per_epoch:.3f}",
                         "elapsed_s": f"{elapsed:.0f}", **{k: f"{m[k]:.4f}" for k in
                                                            ("AP", "AP50", "AP75", "p_at_1_target", "p_at_1_base")}})
        fcsv.flush()
        log.info("validation", step=step, **{k: round(v, 4) for k, v in m.items()})
        if score > best:
            best, best_step = score, step
            save_weights(out, model, mcfg, cfg.text_model, {"step": step, "val_subset": m})
        return score

    def cpu_model() -> Any:
        """The model itself on the CPU, else a CPU copy (the evaluation code feeds CPU tensors)."""
        if dev.type == "cpu":
            return model
        import copy
        return copy.deepcopy(model).cpu()

    log.info("training", params=count_parameters(model), steps_per_epoch=steps_per_epoch, total_steps=total_steps,
             max_minutes=cfg.max_minutes)
    loop = TrainLoop(opt=opt, params=list(model.parameters()), budget=Budget(steps=total_steps, minutes=cfg.max_minutes),
                     schedule=Schedule(cfg.lr, cfg.warmup_steps, anneal_from=0.0, floor=0.02), amp=amp,
                     clip=cfg.clip_max_norm, every=cfg.val_every, log_every=cfg.log_every, dist=proc,
                     desc="mdetr", progress_bar=True)
    acc: dict[str, list[float]] = {}

    def step_fn(k: int) -> tuple[Any, dict[str, float]]:
        epoch = k // steps_per_epoch
        perm = np.random.default_rng([cfg.seed, epoch]).permutation(N)
        j = k % steps_per_epoch
        idx = perm[j * cfg.batch_size:(j + 1) * cfg.batch_size].tolist()
        neg = (np.random.default_rng([cfg.seed, k, 1]).random(len(idx)) < cfg.p_negative).tolist()
        if proc.distributed:  # this rank's slice of the global batch
            idx, neg = idx[lo:hi], neg[lo:hi]
        images, feats, mask, targets = train_data.batch(idx, neg)
        if dev.type != "cpu":
            images, feats, mask, targets = ddp.to_device((images, feats, mask, targets), dev)
        with amp.autocast():
            outputs = net(model.normalize_images(images), feats, mask)
        if amp.on:
            outputs = ddp.to_float(outputs)
        loss, logs = crit(outputs, targets)
        for kk, v in logs.items():
            acc.setdefault(kk, []).append(v)
        return loss, {}

    def on_log(st: LoopState) -> None:
        nonlocal acc
        keys = sorted(acc)
        means = ddp.all_reduce_means([float(np.mean(acc[kk])) for kk in keys], proc)  # global-batch mean
        acc = {}
        if not main:
            return
        row = {kk: f"{m:.4f}" for kk, m in zip(keys, means)}
        writer.writerow({"kind": "train", "step": st.step, "epoch": f"{st.step / steps_per_epoch:.3f}",
                         "elapsed_s": f"{st.elapsed_s:.0f}", "lr": f"{st.lr:.2e}", **row})
        fcsv.flush()
        log.info("train", step=st.step, epoch=round(st.step / steps_per_epoch, 2),
                 elapsed_min=round(st.elapsed_s / 60, 1), lr=f"{st.lr:.2e}", **{kk: float(v) for kk, v in row.items()})

    def on_every(st: LoopState) -> None:
        nonlocal step, elapsed, N, steps_per_epoch
        step, elapsed = st.step, st.elapsed_s
        if not main or st.done:  # the last validation follows the loop
            return
        if cfg.follow:
            try:
                added = train_data.extend(load_examples_from(cfg.data, limit=cfg.limit_images))
            except Exception as exc:  # noqa: BLE001 - a shard being written
                added = 0
                log.warning("rescan failed", error=str(exc))
            if added:
                N = len(train_data)
                steps_per_epoch = max(N // cfg.batch_size, 1)
                log.info("training data grew", added=added, images=N)
        validate()
        _save_state(state, model, opt, step, elapsed, best)
        _plot(csv_path, png_path)

    end = loop.run(step_fn, on_every=on_every, on_log=on_log, start_step=step, start_elapsed=elapsed)
    step, elapsed = end.step, end.elapsed_s
    if not main:
        return {"weights": str(out), "steps": step, "elapsed_min": elapsed / 60, "metrics": None, "rank": proc.rank}
    validate()
    _save_state(state, model, opt, step, elapsed, best)
    fcsv.close()
    _plot(csv_path, png_path)

    final_metrics = None
    if val_data is not None:
        from cell.plugins.grounding.mdetr.checkpoint import load_weights
        best_model, _, _ = load_weights(out)
        final_metrics = evaluate_model(best_model, val_data)
        from cell.plugins.grounding.mdetr.eval import refusal_rates
        final_metrics.update(refusal_rates(best_model, val_data))
        out.with_name(out.stem + ".metrics.json").write_text(json.dumps(final_metrics, indent=1))
        log.info("final validation (all images)", **final_metrics)
    info = {"weights": out.name, "size_mb": out.stat().st_size / 1e6, "params": count_parameters(model),
            "model_config": json.dumps(mcfg.to_dict()), "data_seed": _data_seed(cfg.data),
            "val_seed": _data_seed(cfg.val_data) if cfg.val_data else None, "n_train": N,
            "n_val": len(val_data) if val_data else 0, "command": " ".join(["cell"] + sys.argv[1:]),
            "commit": commit, "steps": step, "epochs": step / steps_per_epoch,
            "elapsed_min": elapsed / 60, "best": best, "best_step": best_step, "final_metrics": final_metrics}
    write_model_card(out.parent / "MODEL_CARD.md", cfg, info)
    return {"weights": str(out), "steps": step, "elapsed_min": elapsed / 60, "metrics": final_metrics}
