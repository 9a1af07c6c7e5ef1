"""The motion planner: current joints → pre-grasp → straight approach → close → lift →
pre-assembly → slow straight final approach along the action's direction → (for insert and
combine: a guarded insertion from just above the rim, with its search alternatives,
:mod:`.insertion`) → open → retreat.

Straight segments are solved by IK at ``cartesian_step`` intervals (each seeded by the last, so
the elbow never flips); free segments are straight lines in joint space, checked for
collisions of the arm's link meshes, the gripper and the held block against the support plane,
the known blocks and the arm itself (:mod:`.collision`, pinocchio + coal), with a raised via
point when the direct line collides. Every trajectory of the plan itself is
time-parameterised by TOPP-RA (:mod:`.timing`), the short slow moves of the search by a quintic
along their waypoints (:func:`cell.core.robot.moves.along`), and the whole plan, alternatives
included, is validated with the driver's :class:`SafetyGuard` before it is returned: nothing
infeasible reaches a driver.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import structlog

from cell.core.data import ContactGuard, GripperCommand, Grasp, JointTrajectory, MotionPlan, MotionRequest, PlanStep
from cell.core.errors import IKInfeasible, SafetyViolation, TrajectoryInfeasible
from cell.core.geometry import invert
from cell.core.robot import gripper as g
from cell.core.robot.moves import along
from cell.core.safety.guard import SafetyGuard
from cell.plugins.motion.pinocchio.collision import CollisionChecker
from cell.plugins.motion.pinocchio.shapes import Box, block_boxes
from cell.plugins.motion.pinocchio.config import PinocchioConfig
from cell.plugins.motion.pinocchio.ik import IKSolver, posture_for
from cell.plugins.motion.pinocchio.insertion import arrival_time, moved, search_axes, search_offsets
from cell.plugins.motion.pinocchio.model import RobotModel
from cell.plugins.motion.pinocchio.scene import SceneEstimate
from cell.plugins.motion.pinocchio.timing import TimingOptions, densify, time_parameterize

log = structlog.get_logger(__name__)


SET_DOWN_GAP = 0.0005
"""Height (m) above the support plane at which side actions open the gripper."""

MIN_SINK = 0.005
"""How far (m) the block must end below the base's top for its placement to be inserted as a
guarded move (insert, combine; a stack ends on the top, 0 m)."""


def translated(T: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``T`` moved by ``d`` (3,) m in the world frame."""
    M = np.array(T, dtype=np.float64)
    M[:3, 3] = M[:3, 3] + np.asarray(d)
    return M


@dataclass
class HeldBlock:
    """The held block's boxes and their poses in the TCP frame (for collision checks)."""

    boxes: list[Box]
    T_tcp_boxes: list[np.ndarray]


class MotionBuilder:
    """Builds the joint-space pieces of a plan for one scene."""

    def __init__(self, robot: RobotModel, ik: IKSolver, cfg: PinocchioConfig) -> None:
        self.robot = robot
        self.ik = ik
        self.cfg = cfg
        self.last_waypoints: list[tuple[str, np.ndarray]] = []
        """(label, K×7 rad) joint waypoints of each trajectory of the last plan (benchmarks)."""
        self.timing = TimingOptions(velocity_scale=cfg.velocity_scale, acceleration_scale=cfg.acceleration_scale,
                                    dt=cfg.control_period)

    # -- geometry ----------------------------------------------------------------------------
    def straight(self, q_start: np.ndarray, T_start: np.ndarray, T_end: np.ndarray, name: str) -> np.ndarray:
        """Joint waypoints (K×7 rad) moving the TCP on a straight line from ``T_start`` (where
        ``q_start`` puts it) to ``T_end`` (same orientation), by IK every ``cartesian_step``."""
        dist = float(np.linalg.norm(T_end[:3, 3] - T_start[:3, 3]))
        n = max(1, int(np.ceil(dist / self.cfg.cartesian_step)))
        qs = [np.asarray(q_start, dtype=np.float64)]
        post = posture_for(T_end)
        for k in range(1, n + 1):
            s = k / n
            T = np.array(T_end)
            T[:3, 3] = (1 - s) * T_start[:3, 3] + s * T_end[:3, 3]
            q = self.ik.track(T, qs[-1])
            if q is None:
                q = self.ik.try_solve(T, qs[-1], q_posture=post, max_iters=60, thorough=False)
            if q is None:
                raise IKInfeasible(f"the straight {name} segment leaves the reachable workspace at "
                                   f"TCP {np.round(T[:3, 3], 4).tolist()} m", T_world_tcp=T)
            if np.max(np.abs(q - qs[-1])) > 0.25:
                raise IKInfeasible(f"the straight {name} segment needs a joint jump of "
                                   f"{np.max(np.abs(q - qs[-1])):.2f} rad (singularity or flip)", T_world_tcp=T)
            qs.append(q)
        return np.array(qs)

    def free(self, q_a: np.ndarray, q_b: np.ndarray, chk: CollisionChecker, width: float,
             held: HeldBlock | None, name: str) -> np.ndarray:
        """Joint waypoints from ``q_a`` to ``q_b`` (rad): the straight joint line, or through a
        raised via point if the line collides. Raises :class:`TrajectoryInfeasible`."""
        line = np.array([q_a, q_b])
        hit = self.path_collision(line, chk, width, held)
        if hit is None:
            return line
        T_a, T_b = self.robot.fk(q_a), self.robot.fk(q_b)
        for rise in (0.12, 0.22):
            T_v = np.array(T_b)
            T_v[:3, 3] = 0.5 * (T_a[:3, 3] + T_b[:3, 3]) + np.array([0.0, 0.0, rise])
            T_v[2, 3] = max(T_v[2, 3], max(T_a[2, 3], T_b[2, 3]) + rise / 2)
            q_v = self.ik.try_solve(T_v, 0.5 * (q_a + q_b))
            if q_v is None:
                continue
            path = np.array([q_a, q_v, q_b])
            if self.path_collision(path, chk, width, held) is None:
                return path
        raise TrajectoryInfeasible(f"the free {name} motion collides ({hit}) and no raised detour is free")

    def path_collision(self, W: np.ndarray, chk: CollisionChecker, width: float, held: HeldBlock | None,
                       step: float = 0.06) -> str | None:
        """First collision along the joint polyline ``W`` sampled every ``step`` rad, or None."""
        D = densify(W, step)
        for q in D[1:-1] if D.shape[0] > 2 else D:
            hit = chk.config_collision(q, width, held.boxes if held else None, held.T_tcp_boxes if held else None)
            if hit:
                return hit
        return None

    def timed(self, W: np.ndarray, name: str, slow: bool = False, guarded: bool = False) -> JointTrajectory:
        """TOPP-RA trajectory through ``W`` (slow: with the approach speed scale; guarded: with
        the insertion's)."""
        vs = self.cfg.velocity_scale * (self.cfg.insert_speed_scale if guarded else
                                        self.cfg.approach_speed_scale if slow else 1.0)
        self.last_waypoints.append((name, np.array(W)))
        return time_parameterize(W, self.robot.limits, self.timing, velocity_scale=vs, name=name)

    def slow_line(self, W: np.ndarray, scale: float | None = None) -> JointTrajectory:
        """A rest-to-rest move through the joint waypoints ``W`` of a short straight segment
        (:func:`cell.core.robot.moves.along`) at ``scale`` (default the insertion's speed scale)
        of the velocity limits: the search moves, dozens per plan, which need no TOPP-RA."""
        k = self.cfg.insert_speed_scale if scale is None else scale
        return along(densify(W, 0.005), self.robot.limits, velocity_scale=self.cfg.velocity_scale * k,
                     acceleration_scale=self.cfg.acceleration_scale * k, dt=self.cfg.control_period)

    def guarded_insertion(self, W: np.ndarray, grasp: Grasp, scene: SceneEstimate, open_cmd: GripperCommand) -> PlanStep:
        """The guarded ``insert`` step along the joint waypoints ``W`` (from just above the rim
        to the release pose) and its search alternatives (:mod:`.insertion`), each the
        insertion shifted and/or turned, the opening and its own retreat. An alternative whose
        straight segments leave the workspace is left out."""
        cfg = self.cfg
        insert = self.timed(W, "insertion", guarded=True)
        T_hov, T_rel = self.robot.fk(W[0]), self.robot.fk(W[-1])
        force = float(cfg.contact_force)
        alternatives = []
        centre = (T_rel @ invert(grasp.T_target_tcp))[:3, 3]
        e1, e2 = search_axes(scene.target, scene.T_world_assembly, scene.up)
        for d1, d2, turn in search_offsets(scene.target, cfg.search_tries, cfg.search_step, cfg.search_turn_deg):
            shift = d1 * e1 + d2 * e2
            T_hov_k = moved(T_hov, centre, shift, scene.up, turn)
            T_rel_k = moved(T_rel, centre, shift, scene.up, turn)
            try:
                q_hov_k = self.ik.track(T_hov_k, W[0])
                if q_hov_k is None:
                    continue
                down = self.straight(q_hov_k, T_hov_k, T_rel_k, "insertion (search)")
                back = self.straight(down[-1], T_rel_k, translated(T_rel_k, -T_rel_k[:3, 2] * cfg.retreat_distance),
                                     "retreat (search)")
            except IKInfeasible:
                continue
            tr = self.slow_line(down)
            alternatives.append((
                PlanStep("search_shift", trajectory=self.slow_line(np.array([W[0], q_hov_k]))),
                PlanStep("insert", trajectory=tr,
                         contact=ContactGuard(max_force=force, arrived_after=arrival_time(tr, self.robot, cfg.arrival_tolerance))),
                PlanStep("open", gripper=open_cmd),
                PlanStep("retreat", trajectory=self.slow_line(back, scale=1.0)),
            ))
        return PlanStep("insert", trajectory=insert,
                        contact=ContactGuard(arrived_after=arrival_time(insert, self.robot, cfg.arrival_tolerance),
                                             alternatives=tuple(alternatives), max_force=force))

    # -- the plan ----------------------------------------------------------------------------
    def build(self, request: MotionRequest, scene: SceneEstimate) -> MotionPlan:
        """The full pick-and-place plan (see the module docstring)."""
        cfg = self.cfg
        self.last_waypoints = []
        grasp = request.grasp
        q0 = np.asarray(request.joint_state.q, dtype=np.float64)
        up = scene.up
        T_g = grasp.T_world_tcp_grasp
        T_pg = translated(T_g, -T_g[:3, 2] * cfg.pregrasp_offset)
        T_rel = translated(grasp.T_world_tcp_place, up * cfg.release_height)
        T_lift = translated(T_g, up * cfg.lift_height)
        extent = max(grasp.width - cfg.open_margin, 0.0)
        base_boxes = block_boxes(scene.base, scene.T_world_base, "base")
        target_boxes = block_boxes(scene.target, scene.T_world_target, "target")
        chk_pick = CollisionChecker(self.robot, scene.plane_target, base_boxes + target_boxes,
                                    plane_margin=cfg.collision_margin, block_margin=cfg.collision_margin)
        base_boxes = base_boxes + list(scene.obstacles)  # carried and placed: clear of what else is seen
        chk_carry = CollisionChecker(self.robot, [scene.plane, scene.plane_target], base_boxes,
                                     plane_margin=cfg.collision_margin, block_margin=cfg.collision_margin)
        T_tcp_t = invert(grasp.T_target_tcp)  # target (estimated representative) in the TCP frame
        held_boxes = block_boxes(scene.target, np.eye(4), "target")
        held = HeldBlock(held_boxes, [T_tcp_t @ b.T for b in held_boxes])

        from cell.plugins.motion.pinocchio.grasp import clear_lane, place_clearance, sink_depth

        chk_place = CollisionChecker(self.robot, scene.plane, base_boxes,
                                     plane_margin=cfg.collision_margin, block_margin=cfg.collision_margin)
        hit, standoff = place_clearance(chk_place, grasp.T_world_tcp_place, extent, grasp.width, scene)
        if hit:
            raise TrajectoryInfeasible(f"the gripper collides at the assembly pose: {hit}")
        lane = cfg.side_preplace_offset
        if scene.side:  # a shorter last slide where a block seen behind the lane leaves no room
            _, lane = clear_lane(chk_carry, grasp.T_world_tcp_place, T_tcp_t, extent, standoff, scene, cfg)
        T_rel = translated(T_rel, -scene.approach * standoff)
        q_g = self.ik.solve(T_g, name="grasp")
        approach = self.straight(q_g, T_g, T_pg, "pre-grasp")[::-1]  # from pre-grasp down to the grasp
        q_pg = approach[0]
        lift = self.straight(q_g, T_g, T_lift, "lift")
        q_rel = self.ik.solve(T_rel, name="assembly (release)")
        insert_from: int | None = None  # index in ``final`` where a guarded insertion starts
        if scene.side:
            T_pp = translated(T_rel, -scene.approach * lane)
            final = self.straight(q_rel, T_rel, T_pp, "final approach")[::-1]
            T_ppp = translated(T_pp, up * cfg.preplace_offset)
            descend = self.straight(final[0], T_pp, T_ppp, "pre-assembly descent")[::-1]
            final = np.vstack([descend, final[1:]])
            slow_from = descend.shape[0] - 1
            # the slide ends release_height above the plane; set the block down before opening
            # (a block let go above a sloped plane can land on an edge and topple: tall pegs)
            drop = max(cfg.release_height - SET_DOWN_GAP, 0.0)
            if drop > 0.0:
                T_set = translated(T_rel, -up * drop)
                set_down = self.straight(q_rel, T_rel, T_set, "set-down")
                final = np.vstack([final, set_down[1:]])
                q_rel, T_rel = set_down[-1], T_set
        else:
            T_pp = translated(T_rel, -scene.approach * cfg.preplace_offset)
            sink = sink_depth(scene)  # the block's bottom at the release pose is sink - release_height below the rim
            hover = sink - cfg.release_height + cfg.insert_hover if sink > MIN_SINK else 0.0
            if 0.0 < hover < cfg.preplace_offset:
                # a sinking fit: the final approach ends just above the rim, the insertion is guarded
                T_hov = translated(T_rel, -scene.approach * hover)
                insertion = self.straight(q_rel, T_rel, T_hov, "insertion")[::-1]
                final = self.straight(insertion[0], T_hov, T_pp, "final approach")[::-1]
                insert_from = final.shape[0] - 1
                final = np.vstack([final, insertion[1:]])
            else:
                final = self.straight(q_rel, T_rel, T_pp, "final approach")[::-1]
            slow_from = 0
        q_pp = final[0]
        retreat = self.straight(q_rel, T_rel, translated(T_rel, -T_rel[:3, 2] * cfg.retreat_distance), "retreat")
        open_cmd = GripperCommand(width=min(grasp.width, g.STROKE), speed=cfg.grip_speed, force=cfg.grip_force)

        open_w = grasp.width
        to_pregrasp = self.free(q0, q_pg, chk_pick, open_w, None, "to pre-grasp")
        transfer = self.free(lift[-1], q_pp, chk_carry, extent, held, "transfer")
        # the final approach: the held block vs the support plane may touch at the end (side
        # actions end on the plane), so only the gripper is checked there
        for q in final[: max(slow_from, 1)]:
            hit = chk_place.config_collision(q, extent, held.boxes, held.T_tcp_boxes)
            if hit:
                raise TrajectoryInfeasible(f"pre-assembly configuration in collision: {hit}")

        steps: list[PlanStep] = [
            PlanStep("preshape", gripper=GripperCommand(width=min(open_w, g.STROKE), speed=g.SPEED_MAX,
                                                        force=cfg.grip_force)),
            PlanStep("to_pregrasp", trajectory=self.timed(to_pregrasp, "to pre-grasp")),
            PlanStep("approach", trajectory=self.timed(approach, "approach", slow=True)),
            PlanStep("close", gripper=GripperCommand(width=max(extent - 0.012, 0.0), speed=cfg.grip_speed,
                                                      force=cfg.grip_force)),
            PlanStep("lift", trajectory=self.timed(lift, "lift")),
            PlanStep("to_preassembly", trajectory=self.timed(transfer, "transfer")),
        ]
        if slow_from > 0:
            steps.append(PlanStep("descend", trajectory=self.timed(final[: slow_from + 1], "pre-assembly descent")))
        if insert_from is None:
            steps.append(PlanStep("final_approach", trajectory=self.timed(final[slow_from:], "final approach", slow=True)))
        else:
            steps += [
                PlanStep("final_approach", trajectory=self.timed(final[: insert_from + 1], "final approach", slow=True)),
                self.guarded_insertion(final[insert_from:], grasp, scene, open_cmd),
            ]
        steps += [
            PlanStep("open", gripper=open_cmd),
            PlanStep("retreat", trajectory=self.timed(retreat, "retreat")),
        ]
        plan = MotionPlan(tuple(steps))
        validate_plan(plan, self.robot, q0, cfg.control_period)
        return plan


def validate_plan(plan: MotionPlan, robot: RobotModel, q0: np.ndarray, dt: float) -> None:
    """Check every trajectory with the driver's :class:`SafetyGuard` (full limits, default
    margin) and that consecutive trajectories join; raise :class:`TrajectoryInfeasible`."""
    guard = SafetyGuard(robot.limits)
    _validate_steps(plan.steps, guard, np.asarray(q0, dtype=np.float64), dt)


def _validate_steps(steps: tuple[PlanStep, ...], guard: SafetyGuard, q_prev: np.ndarray, dt: float) -> None:
    """:func:`validate_plan` for a run of steps from ``q_prev``, the alternatives of a guarded
    step (each from the guarded step's start) included."""
    for step in steps:
        tr = step.trajectory
        if tr is None:
            continue
        if step.contact is not None:
            for alt in step.contact.alternatives:
                _validate_steps(alt, guard, q_prev, dt)
        try:
            guard.check_trajectory(tr, dt=dt, q_start=q_prev)
        except SafetyViolation as exc:
            raise TrajectoryInfeasible(f"the {step.label} trajectory fails the safety guard: {exc}") from exc
        q_prev = tr.q[-1]
