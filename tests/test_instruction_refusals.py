"""Instructions a user may give that must be refused, whatever the grounder: an empty one (the
scene's own instruction is used only when none is given) and one longer than the text encoder
reads (never silently shortened)."""

from __future__ import annotations

import json

import pytest

from cell.core.errors import InstructionError
from cell.core.text.encoder import TextEncoder, TextEncoderConfig

from iiwa_fixtures import restore_logging  # noqa: F401


@pytest.mark.parametrize("text", ["", "   ", "\n\t"])
def test_an_empty_instruction_fails_the_episode_at_grounding(text, capsys, restore_logging):
    from cell.core.cli.main import main
    rc = main(["run", "--plugins", "oracle-grounding,oracle-pose,pybullet", "--seed", "3", "--instruction", text,
               "--json"])
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 1 and not res["success"]
    assert res["failure_stage"] == "grounding" and res["error_type"] == "InstructionError"
    assert res["instruction"] == text  # not replaced by the scene's own instruction


def test_without_an_instruction_the_scene_provides_one(capsys, restore_logging):
    from cell.core.cli.main import main
    main(["run", "--plugins", "oracle-grounding,oracle-pose,pybullet", "--seed", "3", "--json"])
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["instruction"].strip() and res["failure_stage"] != "grounding"


def test_text_beyond_the_encoders_limit_is_refused_not_truncated():
    enc = TextEncoder(TextEncoderConfig(max_tokens=48)).load()
    short = "insert the yellow peg into the blue block with the hole"
    assert enc.encode([short]).features.shape[1] <= 48
    long = short + ", and" + " then wait a little longer" * 12
    with pytest.raises(InstructionError, match="tokens long"):
        enc.encode([long])
    # the same text with a limit that fits it is read whole
    whole = TextEncoder(TextEncoderConfig(max_tokens=512)).load().encode([long])
    assert whole.features.shape[1] > 48


def test_an_assembly_the_blocks_do_not_allow_is_refused_before_any_motion(capsys, restore_logging):
    """Seed 3 shows an orange cube and a red bar: a bar has no hole, so "insert" is impossible."""
    from cell.core.cli.main import main
    rc = main(["run", "--plugins", "mdetr,lanpose,pybullet", "--seed", "3", "--instruction",
               "insert the orange cube into the red bar", "--json"])
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 1 and res["failure_stage"] == "pose" and res["error_type"] == "ImpossibleAssembly"
    assert "no hole" in res["error"]
    assert "execute" not in res["stages"] and "motion" not in res["stages"]


@pytest.mark.parametrize("text", ["what colour is the orange cube?", "throw the red bar at the wall", "qwerty uiop"])
def test_mdetr_refuses_what_is_no_assembly_request_before_any_motion(text, capsys, restore_logging):
    from cell.core.cli.main import main
    rc = main(["run", "--plugins", "mdetr,lanpose,pybullet", "--seed", "3", "--instruction", text, "--json"])
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rc == 1 and res["failure_stage"] == "grounding" and res["error_type"] == "NotAnInstruction"
    assert "motion" not in res["stages"] and "execute" not in res["stages"]


def test_mdetr_grounds_an_operator_sentence_in_its_own_words(capsys, restore_logging):
    """Seed 3 shows an orange cube and a red bar; words the templates never use."""
    from cell.core.cli.main import main
    text = "ok robot, grab the tangerine box and pop it on top of the crimson brick please"
    main(["run", "--plugins", "mdetr,lanpose,pybullet", "--seed", "3", "--instruction", text, "--json"])
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["failure_stage"] not in ("grounding", "pose"), res
    assert res["action"] == "stack"  # read from the words; the scene's own task is another one
