"""The opening in a block's top (core/depth/measure.py ``cavity_kind``) and how it separates hole
blocks, slot blocks and cubes (core/blocks/identify.py ``size_fits_type``): analytic tops and
PyBullet renders."""

from __future__ import annotations

import cv2
import numpy as np

from cell.core.blocks.identify import size_fits_type
from cell.core.depth.measure import BlockSize, cavity_kind


def _top(sx: float, sy: float, opening) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    """Points (1 mm grid) of a block's top face sx × sy m seen from above, 40 mm high, with the
    pixels where ``opening(x, y)`` is true 25 mm lower."""
    xs, ys = np.meshgrid(np.arange(-sx / 2, sx / 2 + 1e-9, 0.001), np.arange(-sy / 2, sy / 2 + 1e-9, 0.001))
    uv = np.stack([xs.ravel(), ys.ravel()], 1)
    h = np.full(len(uv), 0.040)
    h[opening(uv[:, 0], uv[:, 1])] = 0.015
    return uv.astype(np.float32), h


def _kind(uv: np.ndarray, h: np.ndarray) -> str | None:
    return cavity_kind(uv, h, cv2.minAreaRect(uv), float(np.percentile(h, 97)))


def test_a_slot_a_hole_and_a_plain_top_are_told_apart() -> None:
    slot = _top(0.060, 0.040, lambda x, y: np.abs(x) < 0.006)  # 12 mm slot across the 40 mm side
    hole = _top(0.060, 0.060, lambda x, y: x ** 2 + y ** 2 < 0.011 ** 2)  # a 22 mm hole
    plain = _top(0.040, 0.040, lambda x, y: np.zeros_like(x, bool))
    assert _kind(*slot) == "slot"
    assert _kind(*hole) == "hole"
    assert _kind(*plain) is None
    # a hole seen on a footprint cut to 30 mm (the rest hidden) says nothing
    cut = _top(0.060, 0.030, lambda x, y: x ** 2 + y ** 2 < 0.011 ** 2)
    assert _kind(*cut) is None
    # rotated in the table plane: the same answers
    R = np.array([[np.cos(0.6), -np.sin(0.6)], [np.sin(0.6), np.cos(0.6)]], np.float32)
    assert _kind(slot[0] @ R.T, slot[1]) == "slot" and _kind(hole[0] @ R.T, hole[1]) == "hole"


def test_the_opening_decides_between_hole_block_slot_block_and_cube() -> None:
    def size(long, short, cavity, corners=4, fill=1.0):  # type: ignore[no-untyped-def]
        return BlockSize(height=0.040, long=long, short=short, fill=fill, pixels=500, corners=corners, cavity=cavity)

    slot_seen = size(0.060, 0.040, "slot")
    hole_seen = size(0.060, 0.060, "hole")
    cube_seen = size(0.040, 0.040, None)
    assert size_fits_type(slot_seen, "slot_block") is True and size_fits_type(slot_seen, "hole_block") is False
    assert size_fits_type(hole_seen, "hole_block") is True and size_fits_type(hole_seen, "slot_block") is False
    assert size_fits_type(cube_seen, "cube") is True
    assert size_fits_type(cube_seen, "hole_block") is False and size_fits_type(cube_seen, "slot_block") is False
    # sizes only (openings=False): the cube fits both again, the slot block fits the hole block
    assert size_fits_type(cube_seen, "hole_block", openings=False) is True
    assert size_fits_type(slot_seen, "hole_block", openings=False) is True
    # part of the top hidden (three corners, low fill) and no opening seen: a hole block stays possible
    partial = size(0.045, 0.040, None, corners=3, fill=0.7)
    assert size_fits_type(partial, "hole_block") is True and size_fits_type(partial, "slot_block") is True


def test_rendered_hole_and_slot_blocks_show_their_own_opening() -> None:
    """On renders, hole blocks wholly in the picture read "hole" and slot blocks "slot" nearly
    always, never the other (a block the image border cuts may have its opening outside it)."""
    from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig
    from cell.plugins.hardware.pybullet.datagen.generator import ImageGenerator
    from cell.core.depth.measure import measure_region
    from cell.core.depth.segment import segment_block

    gen = ImageGenerator(DatagenConfig())
    seen: dict[str, list] = {"hole_block": [], "slot_block": []}
    try:
        for i in range(10):
            s = gen.generate(11, i)
            for inst in s.instances:
                if inst.type not in seen or inst.visib_fract < 0.9:
                    continue
                x, y, w, h = inst.bbox_visib
                if x < 2 or y < 2 or x + w > s.rgb.shape[1] - 2 or y + h > s.rgb.shape[0] - 2:
                    continue
                found = segment_block(s.depth, s.K, np.array([x, y, x + w, y + h], float))
                if found is not None:
                    seen[inst.type].append(measure_region(found[1]).cavity)
    finally:
        gen.close()
    assert len(seen["hole_block"]) >= 3 and len(seen["slot_block"]) >= 3, {k: len(v) for k, v in seen.items()}
    assert "slot" not in seen["hole_block"] and "hole" not in seen["slot_block"]
    assert np.mean([c == "hole" for c in seen["hole_block"]]) >= 0.7
    assert np.mean([c == "slot" for c in seen["slot_block"]]) >= 0.7


def test_a_box_over_two_touching_blocks_is_not_measured_as_one_block() -> None:
    """``DepthMeasure.single_block``: a lone 40 mm cube measures as a block of some type; two
    touching cubes of the same height are one region that no single type fits (the grounder's
    confidence drops for such a box, ``RoleDecision.measured``)."""
    from cell.plugins.grounding.mdetr.grounder import DepthMeasure
    from cell.plugins.grounding.mdetr.roles import RoleCandidate

    K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
    depth = np.full((480, 640), 0.5, np.float32)
    depth[100:148, 100:148] = 0.46  # a 40 mm cube, 40 mm tall (1 px ≈ 0.83 mm at 0.5 m)
    depth[300:348, 300:396] = 0.46  # two such cubes side by side: one 80 × 40 × 40 region
    scale = np.array([640, 480, 640, 480], float)
    meas = DepthMeasure(depth, K)
    lone = RoleCandidate(0, np.array([98.0, 98, 150, 150]) / scale, 0.9)
    pair = RoleCandidate(1, np.array([298.0, 298, 350, 350]) / scale, 0.9)  # the box covers the left cube only
    table = RoleCandidate(2, np.array([450.0, 100, 500, 150]) / scale, 0.9)
    assert meas.single_block(lone) is True
    assert meas.single_block(pair) is False
    assert meas.single_block(table) is False


def test_a_patch_of_the_top_without_depth_is_an_opening_the_camera_cannot_see_into() -> None:
    """A real depth camera gives no depth at the floor of a hole it looks into obliquely: a hole
    block's top with its hole's pixels missing is not a top "seen whole" (so still a hole block),
    a cube's whole top still is (so no hole block)."""
    from cell.core.blocks.identify import OPENING_GAP
    from cell.core.depth.measure import top_gap

    missing = _top(0.060, 0.060, lambda x, y: np.zeros_like(x, bool))
    keep = missing[0][:, 0] ** 2 + missing[0][:, 1] ** 2 >= 0.011 ** 2
    uv = missing[0][keep]
    gap = top_gap(uv, cv2.minAreaRect(uv), 0.002)
    assert 0.8 * np.pi * 0.011 ** 2 <= gap <= 1.2 * np.pi * 0.011 ** 2, gap
    assert gap >= OPENING_GAP
    whole = _top(0.040, 0.040, lambda x, y: np.zeros_like(x, bool))[0]
    assert top_gap(whole, cv2.minAreaRect(whole), 0.002) < 0.1 * OPENING_GAP

    def size(gap):  # type: ignore[no-untyped-def]
        return BlockSize(height=0.040, long=0.060, short=0.060, fill=0.93, pixels=500, corners=4, cavity=None,
                         top_gap=gap)

    assert size_fits_type(size(gap), "hole_block") is True
    assert size_fits_type(size(0.0), "hole_block") is False


def test_a_thin_footprint_reaches_its_corners_through_lateral_noise() -> None:
    """A tongue's 10 × 40 mm footprint with 1.5 mm of lateral noise still reaches its rectangle's
    corners (a box-shaped block), a peg's 20 mm disc with the same noise does not (a round one)."""
    from cell.core.depth.measure import _corners, _trimmed

    rng = np.random.default_rng(3)
    xs, ys = np.meshgrid(np.arange(-0.005, 0.005 + 1e-9, 0.001), np.arange(-0.020, 0.020 + 1e-9, 0.001))
    plate = np.stack([xs.ravel(), ys.ravel()], 1)
    ang = rng.uniform(0, 2 * np.pi, 1500)
    rad = 0.010 * np.sqrt(rng.uniform(0, 1, 1500))
    disc = np.stack([rad * np.cos(ang), rad * np.sin(ang)], 1)
    plate_corners, disc_corners = [], []
    for k in range(20):
        for pts, out in ((plate, plate_corners), (disc, disc_corners)):
            uv = (pts + rng.normal(0, 0.0015, pts.shape)).astype(np.float32)
            uv, _ = _trimmed(uv, np.zeros(len(uv)))
            out.append(_corners(uv, cv2.minAreaRect(uv), 0.08, 3))
    assert min(plate_corners) >= 1, plate_corners
    assert max(disc_corners) <= 2, disc_corners
