"""The ``lanpose`` pose stage: LanPose on the grounded target and base ROIs plus the instruction."""

from __future__ import annotations

from collections.abc import Sequence

from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import structlog

from cell.core.data import GroundingResult, Observation, PoseResult
from cell.core.errors import ImpossibleAssembly, InstructionError, PoseEstimationFailed, ValidationError
from cell.core.geometry import rot_axis_angle
from cell.core.stages import PoseEstimator, StageContext
from cell.plugins.pose.lanpose.config import DEFAULT_WEIGHTS, LanPoseConfig

if TYPE_CHECKING:
    from cell.core.text.encoder import TextEncoder

log = structlog.get_logger(__name__)

MIN_BOX_PX = 4.0
"""Boxes narrower or lower than this (px) are degenerate."""


def check_box(box: np.ndarray, role: str, width: int, height: int) -> np.ndarray:
    """Validate a grounding box (x1, y1, x2, y2) px against the observation's image size:
    :class:`ValidationError` naming the role and the box when degenerate or outside the image."""
    b = np.asarray(box, dtype=np.float64).reshape(-1)
    if b.shape != (4,) or not np.all(np.isfinite(b)):
        raise ValidationError(f"{role} box must be 4 finite numbers (x1, y1, x2, y2), got {b.tolist()}", field=role)
    x1, y1, x2, y2 = b
    if x2 - x1 < MIN_BOX_PX or y2 - y1 < MIN_BOX_PX:
        raise ValidationError(f"{role} box {b.tolist()} is degenerate (< {MIN_BOX_PX:g} px wide or high)", field=role)
    if x1 < 0 or y1 < 0 or x2 > width or y2 > height:
        raise ValidationError(f"{role} box {b.tolist()} lies outside the {width}×{height} image", field=role)
    return b


def _depth(observation: Observation, what: str) -> np.ndarray:
    """The observation's depth image; :class:`ValidationError` for one without (``what`` needs it)."""
    if observation.depth is None:
        raise ValidationError(f"{what} needs an observation with a depth image", field="depth")
    return observation.depth


def check_box_sizes(observation: Observation, boxes: Sequence[np.ndarray]) -> None:
    """Refuse (:class:`PoseEstimationFailed`) a target or base box no block can fill: smaller
    than the thinnest block part or larger than the largest block at any depth of the camera's
    working range, or, with a depth image, at the depths measured around the box
    (:func:`cell.core.plausibility.box_problem`)."""
    from cell.core.plausibility import box_problem

    for role, box in zip(("target", "base"), boxes):
        why = box_problem(box, observation.camera.intrinsics, observation.depth)
        if why is not None:
            raise PoseEstimationFailed(f"the {role} box {np.round(box, 1).tolist()}: {why}; no block to estimate")


def check_blocks_in_boxes(observation: Observation, boxes: Sequence[np.ndarray]) -> None:
    """Refuse (:class:`PoseEstimationFailed`) a target or base box in which the depth image
    shows no block standing out of the table around it (:func:`cell.core.depth.segment.find_block`
    status ``no_block``): there is nothing there to estimate. Undecidable boxes (no table plane
    around them, most of their pixels without depth, a region merged with a neighbour) pass."""
    from cell.core.depth.segment import find_block

    depth = _depth(observation, "check_blocks_in_boxes")
    for role, box in zip(("target", "base"), boxes):
        found = find_block(depth, observation.camera.intrinsics.K, box)
        if found.status == "no_block":
            raise PoseEstimationFailed(f"the depth image shows no block standing out of the table in the {role} "
                                       f"box {np.round(box, 1).tolist()}: nothing to estimate a pose of")


def phrase_block_type(phrase: str) -> str | None:
    """The block type a grounded phrase names ("the yellow peg" → ``"peg"``), or None when the
    phrase is empty, generic or not parseable."""
    from cell.core.blocks.identify import type_from_phrase
    return type_from_phrase(phrase)


def choose_action(action_prob: Sequence[float], base_type: str, target_type: str) -> str | None:
    """The most probable action (``action_prob``: one probability per
    :data:`~cell.core.data.actions.ACTIONS` entry, from the action head) that the catalogue
    allows for putting a ``target_type`` block on a ``base_type`` block; None if it allows none."""
    from cell.core.assembly.catalog import valid_actions
    from cell.core.data.actions import ACTIONS

    if len(action_prob) != len(ACTIONS):
        raise ValueError(f"action_prob has {len(action_prob)} entries, expected {len(ACTIONS)}")
    valid = set(valid_actions(base_type, target_type))
    ranked = sorted(range(len(ACTIONS)), key=lambda i: -float(action_prob[i]))
    return next((ACTIONS[i] for i in ranked if ACTIONS[i] in valid), None)


def sized_types(observation: Observation, boxes: Sequence[np.ndarray]) -> list[list[str] | None]:
    """Per box (xyxy px), the block types whose size fits the block's depth pixels
    (:func:`cell.core.depth.measure.measure_region`, :func:`cell.core.blocks.identify.size_fits_type`;
    undecidable counts as fitting), or None when nothing can be measured or no type fits."""
    from cell.core.blocks.identify import size_fits_type
    from cell.core.blocks.vocabulary import BLOCK_TYPES
    from cell.core.depth.measure import measure_region
    from cell.core.depth.segment import segment_block

    depth = _depth(observation, "sized_types")
    out: list[list[str] | None] = []
    for box in boxes:
        found = segment_block(depth, observation.camera.intrinsics.K, np.asarray(box, float))
        size = None if found is None else measure_region(found[1])
        ok = None if size is None else [t for t in BLOCK_TYPES if size_fits_type(size, t) is not False]
        out.append(ok or None)
    return out


ACTION_TYPE_MIN_PROB = 0.05
"""The least type-head probability for a type the instruction's action asks for against the
block's measured size (:func:`resolve_block_types`): below it the network rules the type out too,
and the wish is refused as impossible rather than approximated."""


def resolve_block_types(observation: Observation, grounding: GroundingResult, T_cam_rgb: list[np.ndarray],
                        type_prob: np.ndarray | None = None, action: str | None = None
                        ) -> tuple[list[str | None], list[str]]:
    """Types of the (target, base) blocks and where each came from (``"grounding"``, ``"phrase"``,
    ``"network"``, ``"depth"`` or ``"unknown"``).

    The type the grounder read first (``block_type``), else the one the grounded phrase's words
    name. For a generic phrase, with the network's type head
    (``type_prob`` 2×T, BLOCK_TYPES order): the most probable pair that makes a valid assembly,
    the phrase-named types held fixed, among the types whose size fits the block's depth pixels
    (:func:`sized_types`) when the observation has depth. Without it, the type whose shape best explains the depth
    pixels in the box around the RGB pose ``T_cam_rgb[i]`` (camera frame), among the types
    that make a valid assembly with the other block when that one is known. ``action`` (the
    one the grounding stage parsed): the pair must also allow it ("put it into the hole" needs a
    peg); where no pair of the sizes does, the pairs of any size that allow it whose network-given
    types the type head gives at least :data:`ACTION_TYPE_MIN_PROB` (a real sensor widens a
    tongue's 10 mm side past its size), else the pairs without the action.
    """
    from cell.core.assembly.catalog import valid_actions
    from cell.core.blocks.identify import measure_type
    from cell.core.blocks.vocabulary import BLOCK_TYPES
    roles = (grounding.target, grounding.base)
    types: list[str | None] = [r.block_type or phrase_block_type(r.phrase) for r in roles]
    src = ["grounding" if r.block_type else "phrase" if t else "unknown" for r, t in zip(roles, types)]
    if None not in types:
        return types, src
    if type_prob is not None:
        P = np.asarray(type_prob, dtype=np.float64)
        sized = sized_types(observation, [r.box_xyxy for r in roles]) if observation.depth is not None else [None, None]

        def candidate_pairs(use_sizes: bool) -> list[tuple[str, str]]:
            opts = [[t] if t else ((sized[i] if use_sizes else None) or list(BLOCK_TYPES)) for i, t in enumerate(types)]
            return [(a, b) for a in opts[0] for b in opts[1] if valid_actions(b, a)]

        def likely(ab: tuple[str, str]) -> bool:  # the network does not rule out the types it is to give
            return all(types[i] is not None or P[i, BLOCK_TYPES.index(ab[i])] >= ACTION_TYPE_MIN_PROB for i in range(2))

        pairs = candidate_pairs(True) or candidate_pairs(False)  # sizes allow no assembly: the network alone
        if action is not None:
            allowing = [ab for ab in pairs if action in valid_actions(ab[1], ab[0])]
            if not allowing:  # the action outranks a depth size (a sensor widens thin parts) the network doubts
                allowing = [ab for ab in candidate_pairs(False) if action in valid_actions(ab[1], ab[0]) and likely(ab)]
            pairs = allowing or pairs
        if pairs:
            a, b = max(pairs, key=lambda ab: P[0, BLOCK_TYPES.index(ab[0])] * P[1, BLOCK_TYPES.index(ab[1])])
            for i, t in enumerate((a, b)):
                if types[i] is None:
                    types[i], src[i] = t, "network"
            return types, src
    if observation.depth is None:
        return types, src
    T_wc = observation.camera.T_world_cam
    for i in range(2):
        if types[i] is not None:
            continue
        other = types[1 - i]
        cands = list(BLOCK_TYPES)
        if other is not None:
            pair = (lambda c: (other, c)) if i == 0 else (lambda c: (c, other))
            cands = [c for c in cands if valid_actions(*pair(c))] or list(BLOCK_TYPES)
            if action is not None:
                cands = [c for c in cands if action in valid_actions(*pair(c))] or cands
        measured = measure_type(observation.depth, observation.camera.intrinsics.K, T_wc, roles[i].box_xyxy,
                                T_wc @ T_cam_rgb[i], cands)
        if measured is not None:
            types[i], src[i] = measured, "depth"
    return types, src


BORDER_PX = 2.0
"""A box this close to the image border (px) holds a block the border may cut."""

TRUNCATED_STARTS_M: tuple[float, ...] = (0.015, 0.03, 0.045)
"""Extra starts of the model fit (m along the table, towards the cut) for a block the image
border cuts: the network's translation is biased away from the border there (it sees only
part of the block), by more than the fit's pairing distance."""


TRUNCATED_TURNS: tuple[float, ...] = (0.0, np.deg2rad(35.0), -np.deg2rad(35.0), np.deg2rad(70.0), -np.deg2rad(70.0))
"""Yaw offsets (rad, about the table's normal) of the extra starts: the network's yaw is less
sure on a cut block too."""


def _fit_starts(observation: Observation, box: np.ndarray, plane: Any, t: np.ndarray) -> list[np.ndarray]:
    """The network's translation, and for a box at the image border also translations moved
    towards the border(s) it touches, along the table (camera frame, m)."""
    W, H = observation.width, observation.height
    x0, y0, x1, y1 = (float(v) for v in box)
    dirs = []
    for touches, axis, sign in ((x0 < BORDER_PX, 0, -1.0), (x1 > W - BORDER_PX, 0, 1.0),
                                (y0 < BORDER_PX, 1, -1.0), (y1 > H - BORDER_PX, 1, 1.0)):
        if touches:
            v = np.zeros(3)
            v[axis] = sign
            n = np.asarray(plane.n, float)
            v = v - (v @ n) * n  # along the table
            if np.linalg.norm(v) > 1e-6:
                dirs.append(v / np.linalg.norm(v))
    if len(dirs) == 2:
        dirs.append((dirs[0] + dirs[1]) / np.linalg.norm(dirs[0] + dirs[1]))
    return [np.asarray(t, float)] + [np.asarray(t, float) + d * u for u in dirs for d in TRUNCATED_STARTS_M]


def fit_model(observation: Observation, box: np.ndarray, plane: Any, block_type: str, R: np.ndarray,
              t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of a block resting on ``plane`` moved on the table and turned about its normal so
    its catalogue model fits the depth pixels of the block ``box`` (xyxy px) covers
    (:func:`cell.core.depth.segment.segment_block`, :func:`cell.core.depth.fit.fit_on_plane`);
    the input pose when the pixels are not found or the fit is not trusted. Camera frame, m."""
    from cell.core.depth.fit import fit_on_plane
    from cell.core.depth.segment import segment_block

    found = segment_block(_depth(observation, "fit_model"), observation.camera.intrinsics.K, box, plane=plane)
    if found is None:
        return R, t
    best = None
    starts = _fit_starts(observation, box, plane, t)
    turns = (0.0,) if len(starts) == 1 else TRUNCATED_TURNS
    n = np.asarray(plane.n, float)
    for t0 in starts:
        for a in turns:
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = rot_axis_angle(n, a) @ R, t0
            f = fit_on_plane(found[1].points, T, block_type, plane)
            if f is not None and (best is None or (f.residual, -f.inliers) < (best.residual, -best.inliers)):
                best = f
    f = best
    if f is None:
        log.debug("model fit rejected", type=block_type)
        return R, t
    log.debug("model fit", type=block_type, shift_mm=round(f.shift * 1000, 2), turn_deg=round(float(np.degrees(f.turn)), 2),
              residual_mm=round(f.residual * 1000, 2))
    return f.T_cam_block[:3, :3].copy(), f.T_cam_block[:3, 3].copy()


def _pose(R: Any, t: Any, what: str) -> np.ndarray:
    """4×4 float64 pose from a network rotation (3×3) and translation (3,) m; raises
    :class:`PoseEstimationFailed` for a non-finite one or one behind the camera."""
    from cell.core.geometry import orthonormalize

    R_, t_ = R.double().numpy(), t.double().numpy()
    if not (np.all(np.isfinite(R_)) and np.all(np.isfinite(t_))) or t_[2] <= 0:
        raise PoseEstimationFailed(f"LanPose gave an invalid {what} pose (t = {t_.tolist()})")
    T = np.eye(4)
    T[:3, :3] = orthonormalize(R_)
    T[:3, 3] = t_
    return T


class LanPoseEstimator(PoseEstimator[LanPoseConfig]):
    """Target pose from the direct branch on the target ROI; base pose and assembly pose from
    both branches on the base ROI + instruction (OpenCV camera frame, metres)."""

    config_cls: ClassVar[type] = LanPoseConfig
    conformance: ClassVar[dict[str, Any]] = {"max_add_s": 0.1, "min_pass_rate": 0.8}
    """What the shipped weights promise to ``cell plugins check lanpose --conformance`` (on val,
    93 % of object poses are within 0.1 d: weights/MODEL_CARD.md)."""

    model: Any
    """The network (set up by :meth:`_setup`, None after :meth:`_close`)."""
    encoder: TextEncoder | None
    """The frozen text encoder (set up by :meth:`_setup`, None after :meth:`_close`)."""

    def _setup(self, context: StageContext) -> None:
        import torch
        from cell.core.text.encoder import TextEncoder, TextEncoderConfig
        from cell.plugins.pose.lanpose.weights import load_model
        if self.config.threads > 0:
            torch.set_num_threads(self.config.threads)
        path = Path(self.config.weights) if self.config.weights else DEFAULT_WEIGHTS
        self.model, self.meta = load_model(path)
        from cell.core.reader.reader import MAX_TOKENS  # read whatever the grounding stage's reader reads

        self.encoder = TextEncoder(TextEncoderConfig(model=self.config.text_model, max_tokens=MAX_TOKENS)).load()
        if self.encoder.dim != self.model.cfg.text_dim:
            from cell.plugins.pose.lanpose.weights import WeightsError
            raise WeightsError(f"weights {path} expect {self.model.cfg.text_dim}-d text features but text model "
                               f"{self.config.text_model!r} gives {self.encoder.dim}")
        log.debug("lanpose ready", weights=str(path))

    def _close(self) -> None:
        self.model = None
        self.encoder = None

    def _network(self, observation: Observation, grounding: GroundingResult, instruction: str
                 ) -> tuple[list, Any, Any, dict]:
        """(the two boxes xyxy px, their ROIs 2×5, the intrinsics 2×3×3 tensor, the network's
        outputs :func:`~.inference.predict`) for one observation; raises the input errors
        :meth:`estimate` documents."""
        import torch
        from cell.plugins.pose.lanpose.inference import predict, prepare_rois
        if not isinstance(instruction, str) or not instruction.strip():
            raise InstructionError("the instruction is empty")
        W, H = observation.width, observation.height
        boxes = [check_box(grounding.target.box_xyxy, "target", W, H), check_box(grounding.base.box_xyxy, "base", W, H)]
        check_box_sizes(observation, boxes)
        if observation.depth is not None:
            check_blocks_in_boxes(observation, boxes)
        model = self.model
        x, rois = prepare_rois(observation.rgb, boxes, model.cfg.input_res, self.config.pad_scale)
        K = torch.from_numpy(observation.camera.intrinsics.K).float()[None].expand(2, 3, 3)
        size = torch.tensor([[W, H]], dtype=torch.float32).expand(2, 2)
        if self.encoder is None:
            raise RuntimeError("the lanpose estimator is closed; call setup() first")
        tf = self.encoder.encode([instruction])
        return boxes, rois, K, predict(model, x, rois, K, size, tf.features, tf.mask, base_index=1)

    def estimate_network(self, observation: Observation, grounding: GroundingResult, instruction: str) -> PoseResult:
        """The network alone, the paper's setting: the direct branch's target and base poses and
        the language branch's regressed assembly pose from the RGB image, the boxes and the
        instruction; no depth (``observation.depth`` is not read), no support plane, no model
        fit, no catalogue. Block types are not resolved (None)."""
        from dataclasses import replace as _replace

        _, _, _, p = self._network(_replace(observation, depth=None) if observation.depth is not None else observation,
                             grounding, instruction)
        scores = [float(np.clip(v, 0.0, 1.0)) for v in p["mask_mean"].tolist()]
        return PoseResult(T_cam_target=_pose(p["R"][0], p["t"][0], "target"), T_cam_base=_pose(p["R"][1], p["t"][1], "base"),
                          T_cam_assembly=_pose(p["R_asm"][0], p["t_asm"][0], "assembly"),
                          target_score=scores[0], base_score=scores[1], assembly_score=scores[1])

    def estimate(self, observation: Observation, grounding: GroundingResult, instruction: str) -> PoseResult:
        """See :meth:`PoseEstimator.estimate`. Raises :class:`InstructionError` for an empty
        instruction, :class:`ValidationError` for a degenerate box or one outside the image and
        :class:`PoseEstimationFailed` when the network's output is not a valid pose. With a
        depth image the poses are refined from depth, turned to rest on the table plane and
        fitted to the block's catalogue model; the assembly pose is snapped onto the catalogue
        entry of the instruction's action (docs/lanpose.md)."""
        import torch
        from cell.plugins.pose.lanpose.geometry import symmetry_transforms

        boxes, rois, K, p = self._network(observation, grounding, instruction)
        model = self.model
        pose = _pose

        Rs, ts = [p["R"][0], p["R"][1]], [p["t"][0], p["t"][1]]
        types, type_src = resolve_block_types(observation, grounding, [pose(Rs[i], ts[i], "RGB") for i in range(2)],
                                              p["type_prob"].numpy() if "type_prob" in p else None,
                                              action=grounding.action)
        base_syms = None if types[1] is None else torch.from_numpy(
            np.ascontiguousarray(symmetry_transforms(types[1])[:, :3, :3])).float()[None]
        R_asm, t_asm = p["R_asm"][0], p["t_asm"][0]
        planes: list = [None, None]
        axes: list = [None, None]
        if observation.depth is not None:
            from cell.plugins.pose.lanpose.support import align_to_plane, fit_plane, ring_points
            for i in range(2):
                planes[i] = fit_plane(ring_points(observation.depth, observation.camera.intrinsics.K, boxes[i]))
                if planes[i] is not None:
                    R_al, axes[i] = align_to_plane(Rs[i].double().numpy(), planes[i])
                    Rs[i] = torch.from_numpy(R_al)
        if observation.depth is not None:
            from cell.plugins.pose.lanpose.refine import refine_pose
            for i in range(2):
                r = refine_pose(Rs[i].double().numpy(), ts[i].double().numpy(), p["mask_prob"][i].numpy(),
                                p["xyz"][i].numpy(), rois[i].double().numpy(), observation.camera.intrinsics.K,
                                observation.depth, symmetries=symmetry_transforms(types[i]) if types[i] else None)
                Rs[i], ts[i] = torch.from_numpy(r.R), torch.from_numpy(r.t)
        for i in range(2):  # rest on the support plane (needs the type for the half extent)
            if axes[i] is not None and types[i] is not None:
                from cell.core.blocks.catalog import get_block
                from cell.plugins.pose.lanpose.support import lift_to_plane
                ts[i] = torch.from_numpy(lift_to_plane(ts[i].double().numpy(), get_block(types[i]).half_extents[axes[i]],
                                                       planes[i]))
        if observation.depth is not None:
            for i in range(2):
                type_i = types[i]
                if axes[i] is not None and type_i is not None:
                    R_fit, t_fit = fit_model(observation, boxes[i], planes[i], type_i,
                                             Rs[i].double().numpy(), ts[i].double().numpy())
                    Rs[i], ts[i] = torch.from_numpy(R_fit), torch.from_numpy(t_fit)
        if model.cfg.assembly_param != "absolute":  # ΔP composed with the (refined) base pose
            from cell.plugins.pose.lanpose.inference import decode_assembly
            Ra, ta = decode_assembly(model, p["asm_rot6d"], p["asm_out3"], K[1:2], rois[1:2], Rs[1][None].float(),
                                     ts[1][None].float(), base_syms)
            R_asm, t_asm = Ra[0], ta[0]
        T_base = pose(Rs[1], ts[1], "base")
        T_asm = pose(R_asm, t_asm, "assembly")
        if grounding.action is not None and types[0] is not None and types[1] is not None:
            from cell.core.assembly.catalog import why_invalid
            why = why_invalid(types[1], types[0], grounding.action)
            if why is not None:  # a wish the blocks cannot fulfil is refused, never approximated
                raise ImpossibleAssembly(f"the instruction asks for {grounding.action!r} with the {types[0]} as "
                                         f"target and the {types[1]} as base, which these blocks do not allow: {why}")
        if types[0] is not None and types[1] is not None:
            from cell.core.assembly.snap import snap_assembly
            up_cam = np.linalg.inv(observation.camera.T_world_cam)[:3, :3] @ np.array([0.0, 0.0, 1.0])
            action = grounding.action
            if action is None and "action_prob" in p:
                action = choose_action(p["action_prob"][0].tolist(), types[1], types[0])
            sn = snap_assembly(T_asm, T_base, types[1], types[0], up_cam, gate=self.config.snap_gate, action=action)
            log.debug("assembly snap", snapped=sn.snapped, action=sn.action, face=sn.face,
                      distance_mm=round(sn.distance * 1000, 1), types=types, type_source=type_src)
            T_asm = sn.T_cam_assembly
        scores = [float(np.clip(v, 0.0, 1.0)) for v in p["mask_mean"].tolist()]
        return PoseResult(T_cam_target=pose(Rs[0], ts[0], "target"), T_cam_base=T_base, T_cam_assembly=T_asm,
                          target_score=scores[0], base_score=scores[1], assembly_score=scores[1],
                          target_type=types[0], base_type=types[1])
