"""Box refinement from depth (core/depth/segment.py): loose or shifted boxes are tightened to the
visible block, on an analytic depth image and on PyBullet renders with their visible masks."""

from __future__ import annotations

import numpy as np
import pytest

from cell.core.data.grounding import box_iou
from cell.core.depth.segment import BoxRefineConfig, refine_box

K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
H, W = 480, 640


def table_with_blocks() -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """A fronto-parallel table 0.5 m away and three blocks (depth m) with their true boxes:
    ``a`` (3 cm tall), ``b`` touching ``a`` but 2 cm taller, ``c`` alone and small."""
    depth = np.full((H, W), 0.5, np.float32)
    depth[200:260, 300:360] = 0.47  # a
    depth[200:260, 360:400] = 0.45  # b, touching a's right side
    depth[100:120, 100:125] = 0.48  # c
    return depth, {"a": np.array([300.0, 200, 360, 260]), "b": np.array([360.0, 200, 400, 260]),
                   "c": np.array([100.0, 100, 125, 120])}


def test_a_loose_box_is_tightened_to_the_block() -> None:
    depth, truth = table_with_blocks()
    loose = truth["c"] + np.array([-6.0, -5, 7, 4])
    assert box_iou(loose, truth["c"]) < 0.6
    out = refine_box(depth, K, loose)
    assert out is not None and np.abs(out - truth["c"]).max() <= 0.5


def test_a_touching_block_at_another_height_is_left_out() -> None:
    depth, truth = table_with_blocks()
    shifted = truth["a"] + np.array([8.0, -4, 12, 5])  # reaches into b
    out = refine_box(depth, K, shifted)
    assert out is not None and box_iou(out, truth["a"]) > 0.97
    out_b = refine_box(depth, K, truth["b"] + np.array([-9.0, 3, 2, -2]))
    assert out_b is not None and box_iou(out_b, truth["b"]) > 0.97


def test_a_box_too_small_grows_to_the_whole_block() -> None:
    depth, truth = table_with_blocks()
    small = np.array([315.0, 215, 345, 245])  # the centre quarter of a
    out = refine_box(depth, K, small)
    assert out is not None and box_iou(out, truth["a"]) > 0.97


def test_a_block_cut_in_two_by_an_occluder_keeps_both_parts() -> None:
    depth, truth = table_with_blocks()
    depth[225:235, 290:370] = 0.30  # a thin bar far in front of a (a stick, a cable)
    out = refine_box(depth, K, truth["a"] + np.array([-3.0, 2, 3, -2]))
    assert out is not None and box_iou(out, truth["a"]) > 0.95


def test_what_stands_in_front_of_a_block_and_above_it_is_not_the_block() -> None:
    """A card held 15 cm above the table over the middle of block ``a`` (3 cm tall), wholly
    inside its box, and a small block resting on ``a``: neither is part of ``a``, whose
    measured height stays its own. Two parts of a block at the same height, on either side of a
    groove 2 cm deep, are one block."""
    from cell.core.depth.measure import measure_region
    from cell.core.depth.segment import segment_block

    depth, truth = table_with_blocks()
    depth[212:240, 312:340] = 0.35  # the card
    depth[242:258, 330:358] = 0.45  # a 2 cm block resting on a
    found = segment_block(depth, K, truth["a"] + np.array([-3.0, -2, 3, 2]))
    assert found is not None and box_iou(found[0], truth["a"]) > 0.95
    assert abs(measure_region(found[1]).height - 0.03) < 0.003
    depth, truth = table_with_blocks()
    depth[200:260, 320:340] = 0.49  # a groove across a, its floor 1 cm above the table
    found = segment_block(depth, K, truth["a"] + np.array([-3.0, -2, 3, 2]))
    assert found is not None and box_iou(found[0], truth["a"]) > 0.95
    assert abs(measure_region(found[1]).height - 0.03) < 0.003


def test_a_part_hidden_behind_an_occluder_outside_the_box_joins_the_block() -> None:
    """A block half hidden by one in front of it: the detector's box covers the upper part; the
    lower part, mostly outside that box, lies beyond the occluder and joins the block (a region
    at least ``occluded_inside`` inside the box). A separate block beside the box with nothing in
    front of it stays out."""
    depth, truth = table_with_blocks()
    depth[200:300, 300:360] = 0.47  # a, now 100 px tall
    depth[240:255, 280:380] = 0.40  # an occluder across it, well in front
    depth[275:300, 240:295] = 0.47  # another block left of a's lower part, same height, on the table
    full = np.array([300.0, 200, 360, 300])
    upper = np.array([298.0, 198, 362, 275])  # the detector saw the upper part, the occluder, a little below
    out = refine_box(depth, K, upper)
    assert out is not None and box_iou(out, full) > 0.95
    alone = refine_box(depth, K, upper, BoxRefineConfig(occluded_inside=1.1))  # a share no region reaches
    assert alone is not None and alone[3] <= 241  # without the join: the upper part only
    beside = refine_box(depth, K, np.array([238.0, 273, 297, 302]))
    assert beside is not None and box_iou(beside, np.array([240.0, 275, 295, 300])) > 0.95


def test_nothing_is_refined_without_a_block_or_a_plane() -> None:
    depth, _ = table_with_blocks()
    assert refine_box(depth, K, np.array([500.0, 350, 560, 400])) is None  # only table
    assert refine_box(np.zeros((H, W), np.float32), K, np.array([300.0, 200, 360, 260])) is None  # no depth
    assert refine_box(depth, K, np.array([10.0, 10, 10, 40])) is None  # empty box
    cfg = BoxRefineConfig(min_iou=0.9)
    assert refine_box(depth, K, np.array([290.0, 190, 420, 270]), cfg) is None  # found box differs too much


def test_rendered_scenes_boxes_match_the_visible_masks() -> None:
    """On PyBullet renders (the datagen's, with occluders and backgrounds), jittered visible boxes
    refine to IoU > 0.9 with the truth for nearly every block."""
    from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig
    from cell.plugins.hardware.pybullet.datagen.generator import ImageGenerator

    gen = ImageGenerator(DatagenConfig())
    rng = np.random.default_rng(3)
    before, after = [], []
    try:
        for i in range(4):
            s = gen.generate(11, i)
            for inst in s.instances:
                if inst.px_count_visib < 150:
                    continue
                x, y, w, h = inst.bbox_visib
                truth = np.array([x, y, x + w, y + h], float)
                jit = truth + rng.normal(0, 0.1, 4) * np.array([w, h, w, h])
                out = refine_box(s.depth, s.K, jit)
                before.append(box_iou(jit, truth))
                after.append(box_iou(out if out is not None else jit, truth))
    finally:
        gen.close()
    assert len(after) >= 10
    assert np.mean(np.array(after) > 0.9) >= 0.9 and np.mean(after) > np.mean(before) + 0.1


def test_stray_pixels_do_not_widen_the_footprint() -> None:
    """A 40 × 40 mm top 40 mm above the table with 1 % stray points up to 3 cm beside it (flying
    pixels of a real depth camera) measures 40 × 40 mm, not 70."""
    from cell.core.depth.measure import measure_region
    from cell.core.depth.plane import Plane
    from cell.core.depth.segment import BlockRegion

    rng = np.random.default_rng(0)
    top = np.c_[rng.uniform(-0.02, 0.02, (2000, 2)), np.full(2000, 0.46)]
    stray = np.c_[rng.uniform(0.02, 0.05, (20, 1)), rng.uniform(-0.02, 0.02, (20, 1)), np.full(20, 0.47)]
    P = np.vstack([top, stray])
    plane = Plane(np.array([0.0, 0.0, -1.0]), -0.5, 1000)  # the table z = 0.5 m, normal toward the camera
    heights = P @ plane.n - plane.d
    size = measure_region(BlockRegion(P, heights, plane))
    assert size is not None and size.long < 0.041 and size.short < 0.041
    assert size.height == pytest.approx(0.04, abs=0.002)


@pytest.mark.parametrize("sensor", ["ideal", "d435i"])
def test_measured_sizes_fit_each_blocks_own_type(sensor: str) -> None:
    """On renders, a fully visible block measures as its own type (height, footprint, roundness)
    and as few of the others; also through the D435i sensor model (noise, holes, flying
    pixels)."""
    from cell.core.blocks.catalog import all_blocks
    from cell.core.blocks.identify import size_fits_type
    from cell.plugins.hardware.pybullet.datagen.config import DatagenConfig
    from cell.plugins.hardware.pybullet.datagen.generator import ImageGenerator
    from cell.core.depth.measure import measure_region
    from cell.core.depth.segment import segment_block

    types = [b.type for b in all_blocks()]
    gen = ImageGenerator(DatagenConfig(sensor=sensor))
    own, others = [], []
    try:
        for i in range(6):
            s = gen.generate(5, i)
            for inst in s.instances:
                if inst.visib_fract < 0.95 or inst.px_count_visib < 300:
                    continue
                x, y, w, h = inst.bbox_visib
                found = segment_block(s.depth, s.K, np.array([x, y, x + w, y + h], float))
                assert found is not None
                size = measure_region(found[1])
                own.append(size_fits_type(size, inst.type))
                others += [size_fits_type(size, t) for t in types if t != inst.type]
    finally:
        gen.close()
    assert len(own) >= 8
    assert np.mean([v is True for v in own]) >= (0.9 if sensor == "ideal" else 0.75), own
    assert np.mean([v is True for v in others]) <= 0.2


def test_find_block_says_why_nothing_was_refined() -> None:
    """``find_block`` reports the reason: only table → no_block, no depth in the box →
    no_depth, depth in the box but none around it → no_plane, a box far from the region its
    pixels belong to → mismatch; a found block lists its image pixels."""
    from cell.core.depth.segment import find_block

    depth, truth = table_with_blocks()
    assert find_block(depth, K, np.array([500.0, 350, 560, 400])).status == "no_block"
    assert find_block(np.zeros((H, W), np.float32), K, truth["a"]).status == "no_depth"
    mostly_holes = depth.copy()
    rows = np.arange(195, 265)
    mostly_holes[rows[rows % 4 != 0], 295:365] = 0.0  # 3 of 4 rows lost
    assert find_block(mostly_holes, K, truth["a"]).status == "no_depth"
    island = np.zeros((H, W), np.float32)
    island[200:260, 300:360] = depth[200:260, 300:360]
    assert find_block(island, K, truth["a"]).status == "no_plane"
    wide = find_block(depth, K, np.array([290.0, 190, 420, 270]), BoxRefineConfig(min_iou=0.9))
    assert wide.status == "mismatch" and wide.region is None
    found = find_block(depth, K, truth["c"] + np.array([-3.0, -2, 3, 2]))
    assert found.status == "found" and found.box is not None
    rows, cols = found.region.rows, found.region.cols
    assert len(rows) == len(found.region.points)
    # every listed pixel is on block c, and they cover nearly all of its 20×25 px
    assert np.all((rows >= 100) & (rows < 120) & (cols >= 100) & (cols < 125))
    assert len(rows) >= 0.9 * 20 * 25
    z = depth[rows, cols]
    np.testing.assert_allclose(found.region.points[:, 2], z, atol=1e-6)



def test_a_block_at_the_table_edge_is_measured_on_the_table_not_on_the_floor_beyond() -> None:
    """Scene 3300: the tilted table's low corner lies below the floor, and beyond the edge where
    the cube stands the floor rises above the table. On one plane the cube's pixels join the
    floor's and the block grows into it; with the floor told apart as a second surface the cube is
    found as it is (its box, a cube's size)."""
    from cell.core.blocks.identify import size_fits_type
    from cell.core.depth.measure import measure_region
    from cell.core.depth.plane import fit_plane, ring_points
    from cell.core.depth.segment import find_block
    from cell.plugins.hardware.pybullet.camera import D435I_COLOR_640x480
    from cell.plugins.hardware.pybullet.world import PyBulletWorld

    w = PyBulletWorld(intrinsics=D435I_COLOR_640x480)
    try:
        st = w.reset(3300, target_type="cube")
        rgbd = w.render()
        ys, xs = np.nonzero(rgbd.segmentation == w.scene.bodies[st.task.target_id])
        truth = np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], float)
        depth, Kc = rgbd.depth, D435I_COLOR_640x480.K
    finally:
        w.close()
    most = fit_plane(ring_points(depth, Kc, truth, margin=1.0, max_points=1200), iterations=80)
    alone = find_block(depth, Kc, truth, plane=most)  # one plane, the floor's pixels beyond the edge not told apart
    assert alone.status != "found" or box_iou(alone.box, truth) < 0.6
    found = find_block(depth, Kc, truth)
    assert found.status == "found" and box_iou(found.box, truth) > 0.85
    assert size_fits_type(measure_region(found.region), "cube") is True


def test_fit_planes_finds_a_second_surface_only_where_there_is_one() -> None:
    from cell.core.depth.plane import fit_planes

    rng = np.random.default_rng(0)
    xy = rng.uniform(-0.1, 0.1, size=(1200, 2))
    table = np.column_stack([xy, np.full(1200, 0.5)])
    assert len(fit_planes(table)) == 1
    both = table.copy()
    both[:500, 2] = 0.5 + 0.4 * (xy[:500, 0] - 0.02)  # 500 points on a tilted floor, the rest on the table
    planes = fit_planes(both)
    assert len(planes) == 2
    normals = sorted(abs(float(p.n[2])) for p in planes)
    assert normals[0] < 0.95 and normals[1] > 0.999
    noisy = table.copy()
    noisy[:300, 2] += rng.uniform(0.01, 0.05, 300)  # block tops at many heights: no second plane
    assert len(fit_planes(noisy)) == 1
