"""Registry of the core's own verbs beyond ``plugins`` and ``run``; each module adds itself
here so main.py stays small. Plugins add theirs through ``cell_add_commands``."""

from __future__ import annotations

import argparse


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add the core's verbs: eval (episodes, grounding, pose), train reader, calibrate, doctor,
    record-frames."""
    from cell.core.cli import (calibrate_cmd, doctor_cmd, eval_cmd, eval_grounding_cmd, eval_pose_cmd,
                               reader_cmd, record_cmd)

    eval_cmd.add_parser(sub)
    eval_pose_cmd.add_parsers(sub)
    eval_grounding_cmd.add_parser(sub)
    reader_cmd.add_parser(sub)
    calibrate_cmd.add_parser(sub)
    doctor_cmd.add_parser(sub)
    record_cmd.add_parser(sub)
