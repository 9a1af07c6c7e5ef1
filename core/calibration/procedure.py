"""The eye-in-hand calibration procedure through any :class:`cell.core.stages.Driver`.

It uses only what a real driver offers: ``joint_state`` (the flange pose is the forward
kinematics of the measured joints), ``execute`` (smooth joint moves through the driver's
safety guard), and the camera image (``capture_image()`` when the driver has one — it needs no
hand-eye — else ``capture()``). The board must be in view at the start; views are planned
around it with a *prior* hand-eye (the nominal mount), which only has to be good enough to
keep the board in view. On any error the arm is stopped; at the end it returns to the start.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np
import structlog

from cell.core.calibration.charuco import BoardDetection, CharucoBoardSpec, CharucoDetector
from cell.core.calibration.handeye import CalibrationError, HandEyeSolution, solve_hand_eye, transform_error
from cell.core.calibration.views import FlangeKinematics, ViewOptions, camera_views
from cell.core.robot.moves import joint_move
from cell.core.data import CameraIntrinsics
from cell.core.errors import SafetyViolation
from cell.core.geometry import invert
from cell.core.robot.description import default_T_flange_cam
from cell.core.stages import Driver

log = structlog.get_logger(__name__)


@dataclass(frozen=True)
class CalibrationOptions:
    """``board``; ``views`` (where the camera goes); ``velocity_scale`` /
    ``acceleration_scale`` of the joint moves (fractions of the limits); ``settle`` (s) to wait
    before each capture (vibration, rolling shutter); ``min_views``: usable views required;
    ``max_reprojection_px``: views with a worse board fit are dropped; ``return_to_start``;
    ``out_dir``: save each view's image and detection there (None = don't)."""

    board: CharucoBoardSpec = CharucoBoardSpec()
    views: ViewOptions = ViewOptions()
    velocity_scale: float = 0.2
    acceleration_scale: float = 0.2
    settle: float = 0.5
    min_views: int = 8
    max_reprojection_px: float = 2.0
    return_to_start: bool = True
    out_dir: Path | None = None


@dataclass
class CalibrationReport:
    """Result: ``T_flange_cam`` (4×4, m), the chosen ``method``, its ``residual_mm`` /
    ``residual_deg`` (board consistency), every method's, the views used, and — only where a
    simulator knows the truth — ``translation_error_mm`` / ``rotation_error_deg``."""

    T_flange_cam: np.ndarray
    method: str
    residual_mm: float
    residual_deg: float
    methods: list[dict[str, Any]]
    n_views: int
    n_planned: int
    views: list[dict[str, Any]] = field(default_factory=list)
    T_base_board: np.ndarray | None = None
    translation_error_mm: float | None = None
    rotation_error_deg: float | None = None
    seconds: float = 0.0

    def set_truth(self, T_true: np.ndarray) -> None:
        """Record the errors against a known true ``T_flange_cam`` (simulation only); every
        method's errors too."""
        self.translation_error_mm, self.rotation_error_deg = transform_error(self.T_flange_cam, T_true)
        for m in self.methods:
            if m.get("T_flange_cam") is not None:
                m["translation_error_mm"], m["rotation_error_deg"] = transform_error(np.array(m["T_flange_cam"]).reshape(4, 4), T_true)

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict (keys of ``cell calibrate hand-eye --json``)."""
        return {"method": self.method, "residual_mm": self.residual_mm, "residual_deg": self.residual_deg,
                "translation_error_mm": self.translation_error_mm, "rotation_error_deg": self.rotation_error_deg,
                "hand_eye": np.asarray(self.T_flange_cam).reshape(-1).tolist(), "n_views": self.n_views,
                "n_planned": self.n_planned, "methods": self.methods, "views": self.views,
                "T_base_board": None if self.T_base_board is None else self.T_base_board.reshape(-1).tolist(),
                "seconds": self.seconds}


def capture_image(driver: Driver) -> tuple[np.ndarray, CameraIntrinsics]:
    """The camera's RGB image and intrinsics: ``driver.capture_image()`` when the driver has
    it (no hand-eye needed), else ``driver.capture()``."""
    raw = getattr(driver, "capture_image", None)
    if callable(raw):
        frame = raw()
        return frame.rgb, frame.intrinsics
    obs = driver.capture()
    return obs.rgb, obs.camera.intrinsics


def calibrate_hand_eye(driver: Driver, options: CalibrationOptions = CalibrationOptions(), *,
                       prior_T_flange_cam: np.ndarray | None = None,
                       progress: Callable[[int, int, str], None] | None = None) -> CalibrationReport:
    """Move ``driver``'s arm through the calibration views, detect the board in each, solve
    AX = XB with every OpenCV method and keep the best by residual.

    ``prior_T_flange_cam``: hand-eye used to plan the views (default: the nominal mount).
    ``progress(i, n, text)`` is called per view. Raises :class:`CalibrationError` (board not in
    view, too few usable views) and lets driver faults through — the arm is stopped first.
    """
    t0 = time.monotonic()
    driver.require_ready()
    X0 = default_T_flange_cam() if prior_T_flange_cam is None else np.asarray(prior_T_flange_cam, dtype=np.float64)
    kin = FlangeKinematics(driver.joint_limits)
    detector = CharucoDetector(options.board)
    settle = 0.0 if driver.simulated else options.settle
    spec = options.board
    out = options.out_dir
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    flanges: list[np.ndarray] = []
    boards: list[np.ndarray] = []
    records: list[dict[str, Any]] = []

    def shoot(label: str) -> tuple[np.ndarray, BoardDetection | None]:
        q_before = driver.joint_state().q
        rgb, intr = capture_image(driver)
        q_after = driver.joint_state().q
        det = detector.detect(rgb, intr)
        moving = float(np.max(np.abs(q_after - q_before)))
        rec: dict[str, Any] = {"label": label, "q": q_before.tolist(), "corners": 0 if det is None else det.n_corners,
                               "reprojection_px": None if det is None else det.reprojection_rms_px, "used": False}
        if out is not None:
            cv2.imwrite(str(out / f"{label}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        if det is not None and moving < 1e-3 and det.reprojection_rms_px <= options.max_reprojection_px:
            flanges.append(kin.fk(q_before))
            boards.append(det.T_cam_board)
            rec["used"] = True
        elif det is not None:
            rec["why"] = "arm moving during capture" if moving >= 1e-3 else "poor board fit"
        else:
            rec["why"] = "board not detected"
        records.append(rec)
        return q_before, det

    q_start = driver.joint_state().q
    moved = False
    try:
        q_prev, det0 = shoot("view_00_start")
        if det0 is None:
            raise CalibrationError(
                f"the ChArUco board ({spec.squares_x}x{spec.squares_y} squares of {spec.square_length * 1000:.0f} mm, "
                f"{spec.dictionary}) is not in view at the start pose: jog the arm so the camera sees the whole board "
                f"from 0.25-0.45 m, then run the calibration again")
        T_base_board0 = kin.fk(q_prev) @ X0 @ det0.T_cam_board
        views = camera_views(T_base_board0, spec.centre, kin.fk(q_prev) @ X0, options.views)
        for i, T_base_cam in enumerate(views, start=1):
            label = f"view_{i:02d}"
            q_goal = kin.ik(T_base_cam @ invert(X0), q_prev)
            if q_goal is None:
                records.append({"label": label, "used": False, "why": "unreachable"})
                log.info("calibration view unreachable", view=i)
                continue
            try:
                driver.execute(joint_move(q_prev, q_goal, driver.joint_limits, velocity_scale=options.velocity_scale,
                                          acceleration_scale=options.acceleration_scale))
            except SafetyViolation as exc:  # refused before motion: skip this view
                records.append({"label": label, "used": False, "why": f"refused by the safety guard: {exc}"})
                continue
            moved = True
            if settle:
                time.sleep(settle)
            q_prev, _ = shoot(label)
            if progress is not None:
                progress(i, len(views), f"{label}: {records[-1]['corners']} corners")
        if options.return_to_start and moved:
            q_now = driver.joint_state().q
            driver.execute(joint_move(q_now, q_start, driver.joint_limits, velocity_scale=options.velocity_scale,
                                      acceleration_scale=options.acceleration_scale))
    except BaseException:
        driver.stop()
        raise
    used = len(flanges)
    if used < options.min_views:
        why: dict[str, int] = {}
        for r in records:
            if not r["used"]:
                why[r.get("why", "?")] = why.get(r.get("why", "?"), 0) + 1
        raise CalibrationError(f"only {used} usable calibration views (need {options.min_views}); dropped: "
                               + ", ".join(f"{v} {k}" for k, v in why.items())
                               + ". Check the board is flat, well lit and fully in view, or change --distance")
    sol: HandEyeSolution = solve_hand_eye(flanges, boards, spec.outer_corners())
    methods = [{"method": m.method, "residual_mm": m.residual_mm if m.T_flange_cam is not None else None,
                "residual_deg": m.residual_deg if m.T_flange_cam is not None else None, "error": m.error or None,
                "T_flange_cam": None if m.T_flange_cam is None else m.T_flange_cam.reshape(-1).tolist()}
               for m in sol.methods]
    used_records = [r for r in records if r["used"]]
    for r, mm in zip(used_records, sol.per_view_mm):
        r["residual_mm"] = mm
    assert sol.best.T_flange_cam is not None  # the best method is one that solved
    rep = CalibrationReport(sol.best.T_flange_cam, sol.best.method, sol.best.residual_mm, sol.best.residual_deg,
                            methods, used, len(records), records, sol.T_base_board,
                            seconds=time.monotonic() - t0)
    log.info("hand-eye calibrated", method=rep.method, residual_mm=rep.residual_mm, views=used)
    return rep
