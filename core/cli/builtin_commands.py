"""Registry of the core's own verbs beyond ``plugins`` and ``run``; each module adds itself
here so main.py stays small."""

from __future__ import annotations

import argparse


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add the built-in verbs (scene, eval, train, datagen …) as they exist."""
    from cell.core.cli import eval_cmd

    eval_cmd.add_parser(sub)
    from cell.core.cli import datagen_cmd; datagen_cmd.add_parser(sub)
    from cell.core.cli import scene_cmd; scene_cmd.add_parser(sub)
    from cell.core.cli import pose_cmds; pose_cmds.add_parsers(sub)
    from cell.core.cli import grounding_cmds; grounding_cmds.add_parser(sub)
    from cell.core.cli import reader_cmd; reader_cmd.add_parser(sub)
    from cell.core.cli import calibrate_cmd; calibrate_cmd.add_parser(sub)
    from cell.core.cli import doctor_cmd; doctor_cmd.add_parser(sub)
    from cell.core.cli import record_cmd; record_cmd.add_parser(sub)
