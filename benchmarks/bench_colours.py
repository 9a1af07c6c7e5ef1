"""Block colour from pixels: the learned classifier against nearest-nominal-hue rules.

    python benchmarks/bench_colours.py --data data/val,data/val_d435i [--images 300] [--weights FILE]

For every block with ≥ 30 visible pixels in the first N images of each folder, the majority
colour of its visible-mask pixels is compared with the block's colour. Two classifiers side by
side on the same pixels:

- ``learned``: ``mdetr``'s colour classifier (:mod:`cell.plugins.grounding.mdetr.colours`);
- ``nominal_hue``: the rule it replaced — HSV, saturation < 0.22 and value > 0.55 is white,
  else the nominal render hue nearest the pixel's hue if saturation ≥ 0.35 and value > 0.15.

Prints one JSON object (accuracy and confusion per folder and classifier).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def nominal_hue_rule(pixels: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Class indices (into ``CLASSES``) by the nominal-hue rule (the reference is unused)."""
    import cv2

    from cell.core.blocks.vocabulary import COLORS
    from cell.plugins.grounding.mdetr.colours import CLASSES

    def hue(rgb):  # type: ignore[no-untyped-def]
        return float(cv2.cvtColor(np.uint8([[rgb]]), cv2.COLOR_RGB2HSV_FULL)[0, 0, 0]) * 360.0 / 256.0

    names = [c for c in COLORS if c != "white"]
    hues = np.array([hue(COLORS[c]) for c in names])
    hsv = cv2.cvtColor(np.ascontiguousarray(pixels.reshape(1, -1, 3)), cv2.COLOR_RGB2HSV_FULL).reshape(-1, 3)
    h, s, v = hsv[:, 0] * 360.0 / 256.0, hsv[:, 1] / 255.0, hsv[:, 2] / 255.0
    d = np.abs(h[:, None] - hues[None])
    d = np.minimum(d, 360.0 - d)
    out = np.array([CLASSES.index(names[i]) for i in d.argmin(1)])
    out[~((s >= 0.35) & (v > 0.15))] = CLASSES.index("none")
    out[(s < 0.22) & (v > 0.55)] = CLASSES.index("white")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--data", required=True, help="datagen folders, comma-separated")
    ap.add_argument("--images", type=int, default=300)
    ap.add_argument("--weights", default="")
    args = ap.parse_args()

    from cell.plugins.grounding.mdetr.colours import DEFAULT_COLOUR_WEIGHTS, ColourClassifier, block_accuracy

    clf = ColourClassifier.load(args.weights or DEFAULT_COLOUR_WEIGHTS)
    res: dict = {"images": args.images}
    for d in args.data.split(","):
        res[d] = {name: block_accuracy(fn, d, args.images)
                  for name, fn in (("learned", clf.labels), ("nominal_hue", nominal_hue_rule))}
    sys.stdout.write(json.dumps(res) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
