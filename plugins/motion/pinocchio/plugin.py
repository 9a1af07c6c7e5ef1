"""Entry point of the ``pinocchio`` plugin: the grasp and motion stages."""

from __future__ import annotations

import numpy as np
import structlog

from cell.core.data import Grasp, GraspRequest, MotionPlan, MotionRequest
from cell.core.hookspecs import hookimpl
from cell.core.stages import GraspPlanner, MotionPlanner, StageContext
from cell.plugins.motion.pinocchio.config import PinocchioConfig

log = structlog.get_logger(__name__)


class _Planning:
    """Model, IK and helpers shared by both stages (built in ``setup``)."""

    def __init__(self, cfg: PinocchioConfig) -> None:
        from cell.plugins.motion.pinocchio.grasp import GraspEvaluator
        from cell.plugins.motion.pinocchio.ik import IKOptions, IKSolver
        from cell.plugins.motion.pinocchio.model import load_robot_model
        from cell.plugins.motion.pinocchio.plan import MotionBuilder

        import toppra  # noqa: F401 - imported once here (≈0.75 s), not inside an episode

        self.robot = load_robot_model()
        self.ik = IKSolver(self.robot, IKOptions(pos_tol=cfg.ik_pos_tol, rot_tol=float(np.deg2rad(cfg.ik_rot_tol_deg)),
                                                 limit_margin=cfg.ik_limit_margin, solver=cfg.ik_solver))
        self.grasps = GraspEvaluator(self.robot, self.ik, cfg)
        self.motion = MotionBuilder(self.robot, self.ik, cfg)


class PinocchioGraspPlanner(GraspPlanner[PinocchioConfig]):
    """Parallel-jaw grasps from block geometry, checked by IK at grasp and place
    (see :mod:`cell.plugins.motion.pinocchio.grasp`)."""

    config_cls = PinocchioConfig

    def _setup(self, context: StageContext) -> None:
        self.planning = _Planning(self.config)

    def plan_grasp(self, request: GraspRequest) -> Grasp:
        """The best feasible grasp (world frame). Raises NoGraspFound / IKInfeasible."""
        from cell.plugins.motion.pinocchio.scene import estimate_scene

        scene = estimate_scene(request)
        return self.planning.grasps.plan(scene)[0].grasp


class PinocchioMotionPlanner(MotionPlanner[PinocchioConfig]):
    """The pick-and-place motion with TOPP-RA timing (see
    :mod:`cell.plugins.motion.pinocchio.plan`)."""

    config_cls = PinocchioConfig

    def _setup(self, context: StageContext) -> None:
        self.planning = _Planning(self.config)

    def plan_motion(self, request: MotionRequest) -> MotionPlan:
        """A validated plan; raises IKInfeasible / TrajectoryInfeasible (nothing moves)."""
        from cell.plugins.motion.pinocchio.scene import estimate_scene

        scene = estimate_scene(request.context)
        return self.planning.motion.build(request, scene)


@hookimpl
def cell_register_stages(registry):  # type: ignore[no-untyped-def]
    """Register ``pinocchio`` as a grasp and a motion stage (shared config ``[pinocchio]``)."""
    registry.add("grasp", "pinocchio", PinocchioGraspPlanner, PinocchioConfig)
    registry.add("motion", "pinocchio", PinocchioMotionPlanner, PinocchioConfig)
