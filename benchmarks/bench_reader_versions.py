"""Two or more instruction-reader weight files side by side on the same generated sentences.

Each file is scored by ``cell train reader``'s own evaluation (exact-match fractions of the action,
each reference's words and meaning, everything at once; refusals of non-requests and false
refusals) on fresh sentences of today's operator-language generator: the training variety at
two seeds and the held-out variety (words and frames never trained on). A file written before
the generator was last widened has not seen all of its training variety, so this is how a new
reader is compared with the one it replaces.

    python benchmarks/bench_reader_versions.py OLD.safetensors core/reader/weights/reader.safetensors
        [--n 1000] [--seeds 4 1] [--held-seed 5] [--out FILE]

The reader a file replaced is in git history, e.g.
``git show HEAD~1:core/reader/weights/reader.safetensors > /tmp/reader_before.safetensors``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("weights", nargs="+", help="reader weight files (cell train reader)")
    ap.add_argument("--n", type=int, default=1000, help="sentences per set")
    ap.add_argument("--seeds", type=int, nargs="+", default=[4, 1], help="generator seeds of the training variety")
    ap.add_argument("--held-seed", type=int, default=5, help="generator seed of the held-out variety")
    ap.add_argument("--out", default="")
    args = ap.parse_args()
    from cell.core.language.operator import generate_operator_examples
    from cell.core.logs import configure_logging
    from cell.core.reader.reader import load_reader_net
    from cell.core.reader.train import Encoded, evaluate
    from cell.core.text.encoder import TextEncoder, TextEncoderConfig

    configure_logging(level="error")
    nets = {w: load_reader_net(w) for w in args.weights}
    models = {meta.get("text_model", "minilm") for _, meta in nets.values()}
    if len(models) != 1:
        raise SystemExit(f"the files were trained on different text models {sorted(models)}: not comparable")
    enc = TextEncoder(TextEncoderConfig(model=models.pop(), max_tokens=128)).load()
    sets = {f"train_variety_seed{s}": Encoded(generate_operator_examples(args.n, s, "train"), enc, f"seed {s}")
            for s in args.seeds}
    sets[f"held_out_variety_seed{args.held_seed}"] = Encoded(
        generate_operator_examples(args.n, args.held_seed, "held_out"), enc, f"held-out seed {args.held_seed}")
    unique_names = len({Path(w).name for w in args.weights}) == len(args.weights)
    out = {"sentences_per_set": args.n, "readers": {}}
    for w, (net, meta) in nets.items():
        out["readers"][Path(w).name if unique_names else w] = {
            "sha256": meta.get("content_sha256", ""), "trained": {k: meta.get(k, "") for k in ("examples", "seed", "epochs")},
            **{name: evaluate(net, data) for name, data in sets.items()}}
    text = json.dumps(out, indent=1)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
