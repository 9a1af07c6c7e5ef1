"""What makes a reference ambiguous or a type absent once depth is measured
(plugins/grounding/mdetr/grounder.py ``DepthMeasure``, attributes.py ``verify_colors``): two boxes
of one block are one referent; a rival must satisfy the phrase as surely as the choice; a block
the image border cuts is never measured as "not that type"."""

from __future__ import annotations

import numpy as np

from cell.core.data.grounding import box_iou
from cell.plugins.grounding.mdetr.attributes import verify_colors
from cell.plugins.grounding.mdetr.grounder import DepthMeasure
from cell.plugins.grounding.mdetr.roles import RoleCandidate, RoleDecision
from depth_stub import DepthStub

K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
SCALE = np.array([640, 480, 640, 480], float)


def _cand(q: int, box_px: list[float], score: float) -> RoleCandidate:
    return RoleCandidate(q, np.array(box_px, float) / SCALE, score)


def _table() -> np.ndarray:
    return np.full((480, 640), 0.5, np.float32)


def test_two_boxes_of_one_block_are_the_same_block() -> None:
    depth = _table()
    depth[100:148, 100:148] = 0.46  # a 40 mm cube
    depth[100:148, 300:348] = 0.46  # another one
    meas = DepthMeasure(depth, K)
    tight = _cand(0, [98, 98, 150, 150], 0.9)
    loose = _cand(1, [90, 60, 190, 170], 0.8)  # IoU with the tight box < 0.5, but the same block
    other = _cand(2, [298, 98, 350, 150], 0.8)
    assert box_iou(tight.box_xyxy * SCALE, loose.box_xyxy * SCALE) < 0.5
    assert meas.same_block(tight, loose)
    assert not meas.same_block(tight, other)
    assert not meas.same_block(tight, _cand(3, [500, 300, 560, 360], 0.8))  # no block there


def test_a_block_cut_by_the_border_is_not_measured_as_another_type() -> None:
    depth = _table()
    depth[200:248, 0:40] = 0.46  # a block of which the image shows a 33 × 40 mm end (a bar, perhaps)
    depth[200:248, 300:348] = 0.46  # a whole cube
    meas = DepthMeasure(depth, K)
    cut = _cand(0, [0, 198, 44, 250], 0.9)
    whole = _cand(1, [298, 198, 350, 250], 0.9)
    assert meas.cut_by_border(cut) and not meas.cut_by_border(whole)
    assert meas.fits(whole, "cube") is True and meas.fits(whole, "bar") is False
    from cell.core.blocks.identify import size_fits_type
    assert size_fits_type(meas._measured(cut), "bar") is False  # what the visible part measures as
    assert meas.fits(cut, "bar") is None  # undecided: the rest of it may lie outside the image
    assert meas.fits(cut, "cube") is True


def test_a_rival_must_fit_the_type_as_surely_as_the_choice() -> None:
    """"the cylinder": the chosen candidate measures as a cylinder; a close second whose size
    depth cannot decide is no rival, a second measured cylinder is."""
    rgb = np.full((480, 640, 3), 120, np.uint8)
    text = "put the cylinder on the cube"
    a, b, c = _cand(0, [10, 10, 60, 60], 0.8), _cand(1, [200, 10, 250, 60], 0.75), _cand(2, [400, 300, 450, 350], 0.9)
    iou = lambda p, q: box_iou(np.asarray(p), np.asarray(q))  # noqa: E731
    dec = {"target": RoleDecision(a, (b,), (4, 16)), "base": RoleDecision(c, (), (20, 28))}
    undecided = {0: True, 1: None, 2: True}
    out = verify_colors(dec, rgb, text, iou, measure=DepthStub(fits=lambda x, t: undecided[x.query] if t == "cylinder" else True))
    assert out["target"].best.query == 0 and out["target"].alternatives == ()
    measured = {0: True, 1: True, 2: True}
    out = verify_colors(dec, rgb, text, iou, measure=DepthStub(fits=lambda x, t: measured[x.query] if t == "cylinder" else True))
    assert [x.query for x in out["target"].alternatives] == [1]  # two measured cylinders: ambiguous


def _two_blocks(second: str) -> tuple[np.ndarray, np.ndarray]:
    """A red 40 mm cube and a second red block on a grey table 0.5 m away: another 40 mm cube
    (``second="cube"``), a bar lying flat (80 × 40 × 20 mm, ``"bar"``), or a 5 mm sheet as large
    as the bar's footprint (``"sheet"``: no block of the catalogue, e.g. the edge of a raised
    table)."""
    from cell.core.blocks.vocabulary import COLORS

    depth = _table()
    rgb = np.full((480, 640, 3), 120, np.uint8)
    depth[100:148, 100:148] = 0.46
    rgb[100:148, 100:148] = COLORS["red"]
    if second == "cube":
        depth[100:148, 300:348] = 0.46
        rgb[100:148, 300:348] = COLORS["red"]
    else:
        depth[100:148, 300:396] = 0.48 if second == "bar" else 0.495
        rgb[100:148, 300:396] = COLORS["red"]
    return depth, rgb


def test_two_blocks_that_decidedly_fit_the_phrase_are_peers() -> None:
    """"the red cube" with two red 40 mm cubes in view: ambiguous whatever the scores; with the
    second red block a bar lying flat, "the red cube" names one block and "the red block" two;
    a red sheet that measures as no block of the catalogue is no second "red block"."""
    from cell.plugins.grounding.mdetr.grounder import decided_peers

    a, b = _cand(0, [98, 98, 150, 150], 0.9), _cand(1, [298, 98, 350, 150], 0.1)
    d = RoleDecision(a, (b,), (0, 12))
    depth, rgb = _two_blocks("cube")
    assert [p.query for p in decided_peers(d, "the red cube", DepthMeasure(depth, K), rgb)] == [1]
    depth, rgb = _two_blocks("bar")
    meas = DepthMeasure(depth, K)
    assert decided_peers(d, "the red cube", meas, rgb) == ()
    assert [p.query for p in decided_peers(d, "the red block", meas, rgb)] == [1]
    assert decided_peers(d, "the red block left of the cube", meas, rgb) == ()  # a relation: the ratio rule decides
    depth, rgb = _two_blocks("sheet")
    assert decided_peers(d, "the red block", DepthMeasure(depth, K), rgb) == ()


def test_a_long_thin_sheet_is_no_block() -> None:
    """A strip 3 mm wide and 12 cm long standing out of the table (the side face of a raised
    table seen edge-on) holds no block; a 40 mm cube and a tongue standing on its thin side do."""
    depth = _table()
    depth[200:204, 100:250] = 0.47  # the sheet
    depth[300:348, 100:148] = 0.46  # a cube
    depth[300:312, 300:360] = 0.46  # a tongue standing on its thin side: a 10 × 50 mm footprint
    meas = DepthMeasure(depth, K)
    sheet, cube = _cand(0, [98, 198, 252, 206], 0.5), _cand(1, [98, 298, 150, 350], 0.5)
    tongue = _cand(2, [298, 298, 362, 314], 0.5)
    assert meas.is_sheet(sheet) and not meas.is_block(sheet)
    assert meas.is_block(cube) and not meas.is_sheet(cube)
    assert meas.is_block(tongue) and not meas.is_sheet(tongue)
