"""``cell train reader`` and ``cell read``: the learned instruction reader (:mod:`cell.core.reader`)."""

from __future__ import annotations

import argparse

from cell.core.cli.common import verb_subparsers


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``train reader`` and ``read``."""
    tsub = verb_subparsers(sub, "train", "train a learned stage")
    t = tsub.add_parser("reader", help="train the instruction reader on generated operator language",
                        description="Train the instruction reader (core/reader) on sentences of the operator-language "
                                    "generator (core/language/operator.py) and report it on fresh sentences of the "
                                    "training variety and of the held-out variety (words and frames never trained on).")
    t.add_argument("--out", required=True, help="weights file to write (.safetensors)")
    t.add_argument("--examples", type=int, default=40000, help="training sentences")
    t.add_argument("--val-examples", type=int, default=2000, help="sentences per reported split")
    t.add_argument("--epochs", type=int, default=10)
    t.add_argument("--seed", type=int, default=0, help="generator and initialisation seed")
    t.add_argument("--lr", type=float, default=1e-3, help="peak learning rate of the one-cycle schedule")
    t.add_argument("--init", default="", help="reader weights to fine-tune from (default: train from scratch)")
    t.add_argument("--text-model", default="minilm", help="'minilm' (bundled) or a local Hugging Face model folder")
    t.add_argument("--force", action="store_true", help="replace an existing --out")
    t.set_defaults(func=cmd_train_reader)
    r = sub.add_parser("read", help="show what the instruction reader understands of a sentence",
                       description="Read an instruction with the learned reader and print the action, the target and "
                                   "base references and what they name, as JSON; exit 1 when it is no assembly request.")
    r.add_argument("instruction")
    r.add_argument("--weights", default="", help="reader weights (default: the shipped ones)")
    r.set_defaults(func=cmd_read)


def cmd_train_reader(args: argparse.Namespace) -> int:
    from pathlib import Path

    from cell.core.cli.output import check_out_file
    from cell.core.reader.train import train_reader

    check_out_file(Path(args.out), force=args.force)
    metrics = train_reader(args.out, examples=args.examples, seed=args.seed, epochs=args.epochs,
                           val_examples=args.val_examples, text_model=args.text_model, lr=args.lr,
                           init=args.init or None)
    from cell.core.cli.output import emit_json
    emit_json({k: metrics[k] for k in ("val_train_variety", "val_held_out_variety", "seconds")})
    return 0


def cmd_read(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from cell.core.cli.output import emit_json
    from cell.core.reader import InstructionReader

    reading = InstructionReader(args.weights or None).read(args.instruction)
    doc = asdict(reading)
    for role in ("target", "base"):
        ref = getattr(reading, role)
        if ref is not None:
            doc[role]["phrase"] = ref.phrase(reading.text)
    doc["is_request"] = reading.is_request
    emit_json(doc)
    return 0 if reading.is_request else 1
