"""Block colours from pixels, learned from rendered data.

A pixel is classified into one of the block colours of :data:`cell.core.blocks.vocabulary.COLORS`
or ``none`` (table, background, shadow) by a small multilayer perceptron. Its input describes the
pixel relative to its image, so that exposure and white balance, which a real camera varies from
frame to frame, are part of what it learns: the pixel's RGB (0..1), its RGB divided by the image's
per-channel median (the table dominates an image, so this is a grey-world white reference), and
its chromaticity (RGB / (R + G + B)). It is trained on the visible-mask pixels of ``cell datagen``
images (ideal and D435i sensor models alike) with ``cell train colours`` and stored as
safetensors beside the grounding weights (``weights/colours.safetensors``, model card
``weights/MODEL_CARD.md``).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from cell.core.blocks.vocabulary import COLORS

CLASSES: tuple[str, ...] = (*COLORS, "none")
"""The classifier's outputs: the block colours, then ``none``."""
N_FEATURES = 9
DEFAULT_COLOUR_WEIGHTS = Path(__file__).parent / "weights" / "colours.safetensors"


def image_reference(rgb: np.ndarray) -> np.ndarray:
    """Per-channel median (0..255, float) of an H×W×3 uint8 image, on a 1-in-8 grid."""
    sub = np.asarray(rgb)[::8, ::8].reshape(-1, 3)
    return np.maximum(np.median(sub, axis=0).astype(np.float32), 1.0)


def pixel_features(pixels: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """N×:data:`N_FEATURES` float32 features of N×3 uint8 ``pixels`` of an image whose
    :func:`image_reference` is ``reference``."""
    p = np.asarray(pixels, np.float32).reshape(-1, 3)
    rel = p / np.asarray(reference, np.float32)[None] / 2.0
    chroma = p / np.maximum(p.sum(1, keepdims=True), 1.0)
    return np.concatenate([p / 255.0, rel, chroma], axis=1).astype(np.float32)


def build_net(hidden: int = 64) -> Any:
    """The MLP: :data:`N_FEATURES` → hidden → hidden → len(:data:`CLASSES`) logits."""
    from torch import nn

    return nn.Sequential(nn.Linear(N_FEATURES, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(),
                         nn.Linear(hidden, len(CLASSES)))


@dataclass
class ColourClassifier:
    """A trained colour classifier (see the module docstring)."""

    net: Any

    @classmethod
    def load(cls, path: str | Path = DEFAULT_COLOUR_WEIGHTS) -> "ColourClassifier":
        """Load safetensors weights written by :func:`train_colours`; :class:`WeightsError`
        when the file is missing or does not hold this network."""
        from cell.core.errors import WeightsError
        from cell.core.weights import load_verified

        path = Path(path)
        state, meta = load_verified(path, "colour classifier", "cell train colours")
        if "0.weight" not in state or state["0.weight"].ndim != 2:
            raise WeightsError(f"{path} is not a colour classifier: no first layer '0.weight'")
        net = build_net(int(state["0.weight"].shape[0]))
        try:
            net.load_state_dict(state)
        except (RuntimeError, KeyError) as exc:
            raise WeightsError(f"{path} is not a colour classifier: {exc}") from None
        net.eval()
        return cls(net)

    def probabilities(self, pixels: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """N×len(:data:`CLASSES`) class probabilities of N×3 uint8 ``pixels``."""
        import torch

        if len(pixels) == 0:
            return np.zeros((0, len(CLASSES)), np.float32)
        with torch.no_grad():
            logits = self.net(torch.from_numpy(pixel_features(pixels, reference)))
        return torch.softmax(logits, 1).numpy()

    def labels(self, pixels: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """N class indices (into :data:`CLASSES`) of N×3 uint8 ``pixels``."""
        return self.probabilities(pixels, reference).argmax(1)

    def fraction(self, pixels: np.ndarray, reference: np.ndarray, colour: str) -> float:
        """Fraction of ``pixels`` classified as ``colour``."""
        if len(pixels) == 0:
            return 0.0
        return float(np.mean(self.labels(pixels, reference) == CLASSES.index(colour)))


_DEFAULT: ColourClassifier | None = None


def default_classifier() -> ColourClassifier:
    """The shipped classifier (loaded once per process)."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = ColourClassifier.load()
    return _DEFAULT


# -- data ----------------------------------------------------------------------------------------
def iter_blocks(data_dir: str | Path, limit: int = 0):  # type: ignore[no-untyped-def]
    """Yield (rgb H×W×3 uint8, [(colour, visible mask H×W bool)], all-blocks mask) per image of
    a ``cell datagen`` folder (its first ``limit`` images; 0 = all)."""
    import cv2

    n = 0
    for f in sorted(Path(data_dir).glob("*/*/scene_grounding.json")):
        d = json.loads(f.read_text())
        shard = f.parent
        by_image: dict[int, list[dict[str, Any]]] = {}
        for a in d["annotations"]:
            by_image.setdefault(a["image_id"], []).append(a)
        for im in d["images"]:
            bgr = cv2.imread(str(shard / "rgb" / Path(im["file_name"]).name))
            if bgr is None:
                continue
            rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
            blocks, union = [], np.zeros(rgb.shape[:2], bool)
            for a in by_image.get(im["id"], []):
                m = cv2.imread(str(shard / "mask_visib" / f"{im['im_id']:06d}_{a['gt_id']:06d}.png"), cv2.IMREAD_GRAYSCALE)
                if m is None:
                    continue
                mask = m > 127
                union |= mask
                blocks.append((a["color"], mask))
            yield rgb, blocks, union
            n += 1
            if limit and n >= limit:
                return


def sample_pixels(data_dirs: Sequence[str | Path], limit: int, per_block: int = 150, per_table: int = 300,
                  seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(features N×F, labels N) sampled from the visible masks (block colours) and from outside
    every mask (``none``; pixels within 3 px of a mask are left out) of the first ``limit``
    images of each folder."""
    import cv2

    rng = np.random.default_rng(seed)
    feats, labels = [], []
    for data_dir in data_dirs:
        for rgb, blocks, union in iter_blocks(data_dir, limit):
            ref = image_reference(rgb)
            for colour, mask in blocks:
                ys, xs = np.nonzero(mask)
                if len(ys) == 0:
                    continue
                k = rng.choice(len(ys), size=min(per_block, len(ys)), replace=False)
                feats.append(pixel_features(rgb[ys[k], xs[k]], ref))
                labels.append(np.full(len(k), CLASSES.index(colour)))
            near = cv2.dilate(union.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
            ys, xs = np.nonzero(~near)
            if len(ys):
                k = rng.choice(len(ys), size=min(per_table, len(ys)), replace=False)
                feats.append(pixel_features(rgb[ys[k], xs[k]], ref))
                labels.append(np.full(len(k), CLASSES.index("none")))
    return np.concatenate(feats), np.concatenate(labels)


def block_accuracy(predict, data_dir: str | Path, limit: int = 0, min_pixels: int = 30) -> dict[str, Any]:  # type: ignore[no-untyped-def]
    """How often the majority colour of a block's visible pixels is the block's colour, and
    the fractions of a block's pixels classified as its own colour (median, 10th percentile)
    and as the most frequent other colour (90th percentile): the fractions the grounder's
    colour checks threshold.
    ``predict(pixels N×3 uint8, reference 3) -> class indices`` (into :data:`CLASSES`);
    blocks with fewer than ``min_pixels`` visible pixels are left out."""
    right, total = 0, 0
    own, other = [], []
    confusion: dict[str, dict[str, int]] = {}
    for rgb, blocks, _ in iter_blocks(data_dir, limit):
        ref = image_reference(rgb)
        for colour, mask in blocks:
            px = rgb[mask]
            if len(px) < min_pixels:
                continue
            lab = np.asarray(predict(px, ref))
            counts = np.bincount(lab, minlength=len(CLASSES))[:len(COLORS)]
            got = CLASSES[int(counts.argmax())] if counts.sum() else "none"
            k = CLASSES.index(colour)
            own.append(counts[k] / len(lab))
            other.append(np.delete(counts, k).max() / len(lab))
            total += 1
            right += int(got == colour)
            confusion.setdefault(colour, {}).setdefault(got, 0)
            confusion[colour][got] += 1
    return {"blocks": total, "accuracy": right / max(total, 1),
            "own_fraction_median": float(np.median(own)) if own else 0.0,
            "own_fraction_p10": float(np.percentile(own, 10)) if own else 0.0,
            "other_fraction_p90": float(np.percentile(other, 90)) if other else 0.0,
            "confusion": confusion}


# -- training ------------------------------------------------------------------------------------
def train_colours(data_dirs: Sequence[str | Path], out: str | Path, *, images: int = 1500, epochs: int = 6,
                  hidden: int = 64, lr: float = 3e-3, batch_size: int = 4096, seed: int = 0,
                  val_dirs: Sequence[str | Path] = (), val_images: int = 200) -> dict[str, Any]:
    """Train the classifier on pixels of ``data_dirs`` (the first ``images`` of each); write
    ``out`` (safetensors, with the training record in its metadata) and return the metrics,
    including per-block accuracy on ``val_dirs``."""
    import torch
    from safetensors.torch import save_file
    from tqdm import tqdm

    torch.manual_seed(seed)
    t0 = time.perf_counter()
    X, y = sample_pixels(data_dirs, images, seed=seed)
    net = build_net(hidden)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    Xt, yt = torch.from_numpy(X), torch.from_numpy(y.astype(np.int64))
    weights = torch.from_numpy((len(y) / (len(CLASSES) * np.maximum(np.bincount(y, minlength=len(CLASSES)), 1)))
                               .astype(np.float32))
    loss_fn = torch.nn.CrossEntropyLoss(weight=weights)
    steps = epochs * ((len(y) + batch_size - 1) // batch_size)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps)
    g = torch.Generator().manual_seed(seed)
    net.train()
    bar = tqdm(total=steps, desc="train colours", unit="step")
    for _ in range(epochs):
        perm = torch.randperm(len(y), generator=g)
        for s in range(0, len(y), batch_size):
            idx = perm[s:s + batch_size]
            loss = loss_fn(net(Xt[idx]), yt[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            bar.update(1)
    bar.close()
    net.eval()
    with torch.no_grad():
        train_acc = float((net(Xt).argmax(1) == yt).float().mean())
    clf = ColourClassifier(net)
    metrics: dict[str, Any] = {"pixels": int(len(y)), "pixel_accuracy_train": train_acc,
                               "seconds": round(time.perf_counter() - t0, 1)}
    for v in val_dirs:
        metrics[f"block_accuracy {v}"] = block_accuracy(clf.labels, v, val_images)["accuracy"]
    from cell.core.weights import DIGEST_KEY, tensor_digest

    state = {k: v.contiguous() for k, v in net.state_dict().items()}
    meta = {DIGEST_KEY: tensor_digest(state), "classes": json.dumps(CLASSES), "data": json.dumps([str(d) for d in data_dirs]), "images": str(images),
            "epochs": str(epochs), "seed": str(seed), "metrics": json.dumps(metrics)}
    save_file(state, str(out), metadata=meta)
    return metrics
