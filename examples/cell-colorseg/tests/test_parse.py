"""The rule-based parser on generated and hand-written instructions."""

import numpy as np
import pytest

from cell.core.errors import InstructionError
from cell.core.language import SceneBlock, generate_instruction
from cell_colorseg.parse import parse_instruction


def test_parses_generated_instructions():
    rng = np.random.default_rng(0)
    scene = [SceneBlock(1, "peg", "yellow", (0.0, 0.0, 0.4)), SceneBlock(2, "hole_block", "blue", (0.1, 0.0, 0.4)),
             SceneBlock(3, "cube", "red", (-0.1, 0.05, 0.45))]
    ok = 0
    for _ in range(60):
        ins = generate_instruction(scene, 1, 2, "insert", rng)
        p = parse_instruction(ins.text)
        fits = all(m.color in (None, b.color) and m.type in (None, b.type)
                   for m, b in ((p.target, scene[0]), (p.base, scene[1])))
        ok += fits and p.target.span == ins.target_span and p.base.span == ins.base_span
    assert ok >= 55


def test_relations_and_base_first():
    p = parse_instruction("The red cube is the base: stack the cube left of the blue bar on it")
    assert p.base.color == "red" and p.target.relation == "left" and p.target.anchor.type == "bar"
    assert p.action == "stack"
    with pytest.raises(InstructionError):
        parse_instruction("")
    with pytest.raises(InstructionError):
        parse_instruction("stack it")
