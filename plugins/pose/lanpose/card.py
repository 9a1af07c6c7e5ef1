"""The model card written beside trained weights (``<weights>.md``)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

PAPER_TABLE_II = {"object": {"add_0.1d": 98.09}, "assembly": {"add_0.1d": 93.55}}
"""The paper's Table II means (ADD(-S)-0.1d, %), the figures a trained model is compared with."""


def write_model_card(weights: Path, *, summary: dict[str, Any], data: str, seed: int, command: str,
                     table: dict[str, Any] | None = None, extra: str = "") -> Path:
    """Write ``weights`` with suffix ``.md``: data and seed, command, commit, training summary and
    (when given) the measured Table II beside the paper's."""
    from cell.core.weights import source_commit
    weights = Path(weights)
    lines = [f"# LanPose weights `{weights.name}`", "",
             f"- data: `{data}` (training seed of the data: see its dataset.json); training seed {seed}",
             f"- command: `{command}`", f"- commit: {summary.get('commit') or source_commit()}",
             f"- size: {weights.stat().st_size / 1e6:.2f} MB" if weights.exists() else "- size: ?", "",
             "## Training summary", "", "```json", json.dumps(summary, indent=1), "```", ""]
    if table is not None:
        from cell.core.evaluation.pose import METRICS
        lines += ["## Table II (measured)", ""]
        for part in ("object", "assembly"):
            lines += [f"### {part} pose", "", "| block | " + " | ".join(METRICS) + " |", "|---" * (len(METRICS) + 1) + "|"]
            for b, v in table[part]["per_block"].items():
                lines.append(f"| {b} | " + " | ".join(f"{v[m]:.2f}" for m in METRICS) + " |")
            lines.append("| **mean** | " + " | ".join(f"{table[part]['mean'][m]:.2f}" for m in METRICS) + " |")
            lines.append("| paper mean | " + " | ".join(str(PAPER_TABLE_II[part].get(m, "–")) for m in METRICS) + " |")
            lines.append("")
    if extra:
        lines += [extra, ""]
    out = weights.with_suffix(".md")
    out.write_text("\n".join(lines))
    return out
