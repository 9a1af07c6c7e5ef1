"""A place in the picture settles a choice between blocks that fit a phrase equally."""

from __future__ import annotations

import numpy as np
import pytest

from cell.plugins.grounding.mdetr.places import PLACE_MARGIN, pick_by_place, place_score
from cell.plugins.grounding.mdetr.roles import RoleCandidate, RoleDecision


def _box(cx: float, cy: float, s: float = 0.1) -> np.ndarray:
    return np.array([cx - s / 2, cy - s / 2, cx + s / 2, cy + s / 2])


@pytest.mark.parametrize("place,want", [("left", 0), ("right", 2), ("top", 1), ("bottom", 0), ("top right", 1),
                                        ("bottom left", 0), ("middle", 2)])
def test_the_block_farthest_that_way_is_picked(place, want):
    boxes = [_box(0.1, 0.8), _box(0.5, 0.1), _box(0.6, 0.5)]
    assert pick_by_place(boxes, place) == want


def test_no_pick_when_nothing_stands_out_or_one_box():
    assert pick_by_place([_box(0.30, 0.5), _box(0.30 + PLACE_MARGIN / 2, 0.5)], "left") is None
    assert pick_by_place([_box(0.3, 0.5)], "left") is None
    with pytest.raises(ValueError):
        place_score(_box(0.5, 0.5), "upstairs")


class _Rivals:
    """The grounder's own settle_by_place on a decision whose rivals are given."""

    def __init__(self, rivals):  # type: ignore[no-untyped-def]
        self._rivals = rivals

    def rivals(self, d):  # type: ignore[no-untyped-def]
        return self._rivals


def test_settle_by_place_makes_the_picked_rival_the_choice():
    from cell.plugins.grounding.mdetr.grounder import MdetrGrounder

    a = RoleCandidate(0, _box(0.8, 0.5), 0.6)
    b = RoleCandidate(1, _box(0.2, 0.5), 0.55)
    c = RoleCandidate(2, _box(0.5, 0.9), 0.1)
    d = RoleDecision(best=a, alternatives=(b, c), span=(0, 5))
    settled = MdetrGrounder.settle_by_place(_Rivals([b]), d, "left")
    assert settled.best.query == 1
    assert [x.query for x in settled.alternatives] == [2]  # the picked and the old choice are no rivals
    assert MdetrGrounder.settle_by_place(_Rivals([b]), d, None) is d
    assert MdetrGrounder.settle_by_place(_Rivals([]), d, "left") is d
    assert MdetrGrounder.settle_by_place(_Rivals([b]), d, "top") is d  # same height: nothing stands out
