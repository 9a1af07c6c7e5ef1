"""The simulated arm: the project URDF (iiwa 14 + 2F-140 proxy + D435i) in a PyBullet world.

:class:`RobotSim` loads only the robot, at a base pose ``T_world_base``; the scene (plane,
table, blocks) is added by other code to the same client. The arm is position-controlled with
torque caps from the project's limit table; commands are meant to arrive as a stream at the
controller period (5 ms), each one held over a few physics sub-steps. The gripper closes in
position control with a force cap (the 2F-140's FORCE register) and a speed cap, and reports
whether its fingers stopped on an object before reaching the commanded width (gOBJ).

Physics defaults (:class:`PhysicsSettings`): dt = 1 ms (5 sub-steps per 5 ms command), 100
solver iterations, gravity −9.81 m/s², pads μ = 0.8 with spinning friction 0.002; settings
that hold 40–100 N grasps of small blocks without slip in the project's measurements.

Frames: world poses are 4×4 arrays ``T_world_<frame>`` (metres); see
:mod:`cell.core.robot.description` for the robot's frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import pybullet as p
import structlog
from scipy.spatial.transform import Rotation

from cell.core.data import JointState
from cell.core.errors import ValidationError
from cell.core.geometry import check_transform
from cell.core.robot import description as desc
from cell.core.robot import gripper as grip
from cell.core.robot.limits import JOINT_NAMES, TORQUE

log = structlog.get_logger(__name__)


@dataclass(frozen=True)
class PhysicsSettings:
    """PyBullet world settings: ``time_step`` (s), ``solver_iterations``, ``gravity`` (m/s²,
    along world z)."""

    time_step: float = 1.0 / 1000.0
    solver_iterations: int = 100
    gravity: float = -9.81


def configure_physics(client: int, settings: PhysicsSettings = PhysicsSettings()) -> None:
    """Apply ``settings`` to the PyBullet ``client``."""
    p.setGravity(0.0, 0.0, settings.gravity, physicsClientId=client)
    p.setPhysicsEngineParameter(fixedTimeStep=settings.time_step, numSolverIterations=settings.solver_iterations,
                                numSubSteps=0, deterministicOverlappingPairs=1, physicsClientId=client)


def pose_to_pybullet(T: np.ndarray) -> tuple[list[float], list[float]]:
    """(position, quaternion xyzw) of a 4×4 transform."""
    return list(map(float, T[:3, 3])), list(map(float, Rotation.from_matrix(T[:3, :3]).as_quat()))


def pose_from_pybullet(pos: tuple[float, ...], quat: tuple[float, ...]) -> np.ndarray:
    """4×4 transform from a PyBullet position and quaternion (xyzw)."""
    T = np.eye(4)
    T[:3, :3] = np.array(p.getMatrixFromQuaternion(quat)).reshape(3, 3)
    T[:3, 3] = pos
    return T


@dataclass(frozen=True)
class GripperResult:
    """Outcome of a gripper motion.

    ``width``: final opening between the pads (m). ``object_detected``: the fingers stopped on
    something before the commanded width (the 2F-140's gOBJ 1 or 2). ``status``:
    ``"at_target"`` (gOBJ 3), ``"contact_closing"`` (gOBJ 2), ``"contact_opening"`` (gOBJ 1)
    or ``"timeout"``. ``duration``: simulated seconds the motion took.
    """

    width: float
    object_detected: bool
    status: str
    duration: float


@dataclass(frozen=True)
class Contact:
    """One contact point: the robot ``link`` name, the other ``body`` id and ``other_link``
    index (−1 = base), ``distance`` (m, < 0 = penetration), world ``position`` on the robot
    (m) and ``normal_force`` (N)."""

    link: str
    body: int
    other_link: int
    distance: float
    position: np.ndarray
    normal_force: float


class RobotSim:
    """The robot in a PyBullet world.

    ``client``: an existing PyBullet client id to attach to; when None a new one is connected
    (``gui`` chooses GUI over DIRECT) and owned (``close`` disconnects it). ``T_world_base``:
    the base pose (4×4, m; identity by default). ``T_flange_cam``: the hand-eye transform of
    the camera frame. ``physics``: settings applied when the sim owns its client or when
    ``configure`` is True. ``position_gain`` / ``velocity_gain``: PyBullet motor gains of the
    arm. ``pad_friction``: the pads' lateral friction coefficient.
    """

    def __init__(self, *, client: int | None = None, gui: bool = False, T_world_base: np.ndarray | None = None,
                 T_flange_cam: np.ndarray | None = None, physics: PhysicsSettings | None = None,
                 configure: bool | None = None, position_gain: float = 0.2, velocity_gain: float = 1.0,
                 pad_friction: float = 0.8, q0: np.ndarray | None = None) -> None:
        self._owns = client is None
        self.client: int = p.connect(p.GUI if gui else p.DIRECT) if client is None else int(client)
        self.physics = physics or PhysicsSettings()
        if configure or (configure is None and self._owns):
            configure_physics(self.client, self.physics)
        else:
            self.physics = PhysicsSettings(
                time_step=float(p.getPhysicsEngineParameters(physicsClientId=self.client)["fixedTimeStep"]))
        self.T_world_base = np.eye(4) if T_world_base is None else np.array(check_transform(T_world_base, "T_world_base"))
        self.T_flange_cam = desc.default_T_flange_cam() if T_flange_cam is None else np.array(
            check_transform(T_flange_cam, "T_flange_cam"))
        self.urdf_path = desc.robot_urdf_path(self.T_flange_cam)
        pos, quat = pose_to_pybullet(self.T_world_base)
        self.body: int = p.loadURDF(str(self.urdf_path), pos, quat, useFixedBase=True,
                                    flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=self.client)
        self.link_index: dict[str, int] = {desc.BASE: -1}
        joint_index: dict[str, int] = {}
        for i in range(p.getNumJoints(self.body, physicsClientId=self.client)):
            info = p.getJointInfo(self.body, i, physicsClientId=self.client)
            joint_index[info[1].decode()] = i
            self.link_index[info[12].decode()] = i
        self.arm_joints: list[int] = [joint_index[n] for n in JOINT_NAMES]
        # a joint force/torque sensor on the fixed joint between link 7 and the gripper: the
        # wrist force/torque sensor (on the real arm, the external-torque estimate)
        self._wrist_joint = joint_index.get("flange_joint")
        if self._wrist_joint is not None:
            p.enableJointForceTorqueSensor(self.body, self._wrist_joint, 1, physicsClientId=self.client)
        self.finger_joints: list[int] = [joint_index[n] for n in desc.FINGER_JOINT_NAMES]
        self.position_gain = float(position_gain)
        self.velocity_gain = float(velocity_gain)
        self._forces = [float(f) for f in TORQUE]
        for link in self.finger_joints:
            p.changeDynamics(self.body, link, lateralFriction=pad_friction, spinningFriction=0.002,
                             rollingFriction=0.0, frictionAnchor=1, physicsClientId=self.client)
        for j in range(-1, p.getNumJoints(self.body, physicsClientId=self.client)):
            p.changeDynamics(self.body, j, linearDamping=0.0, angularDamping=0.0, physicsClientId=self.client)
        self._gear = p.createConstraint(self.body, self.finger_joints[0], self.body, self.finger_joints[1],
                                        p.JOINT_GEAR, [0, 1, 0], [0, 0, 0], [0, 0, 0], physicsClientId=self.client)
        p.changeConstraint(self._gear, gearRatio=-1.0, maxForce=500.0, erp=0.2, physicsClientId=self.client)
        self._grip_force = grip.FORCE_MIN
        self._grip_speed = grip.SPEED_MAX
        self._finger_target = grip.finger_position(grip.STROKE)
        self.sim_time = 0.0
        self._q_cmd = np.array(desc.HOME_Q if q0 is None else q0, dtype=np.float64)
        self.reset_joints(self._q_cmd, grip.STROKE)
        log.debug("robot_sim.loaded", urdf=str(self.urdf_path), client=self.client, dt=self.physics.time_step)

    # --- lifecycle -----------------------------------------------------------------------------

    def close(self) -> None:
        """Remove the robot; disconnect the client if this sim created it. Idempotent."""
        if self.client < 0:
            return
        if self._owns:
            if p.isConnected(self.client):
                p.disconnect(self.client)
        elif p.isConnected(self.client):
            p.removeBody(self.body, physicsClientId=self.client)
        self.client = -1

    def __enter__(self) -> "RobotSim":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- state ---------------------------------------------------------------------------------

    def reset_joints(self, q: np.ndarray, finger_width: float | None = None) -> None:
        """Teleport the arm to ``q`` (rad) at rest, and the fingers to ``finger_width`` (m, kept
        when None); the hold targets become these positions. Set-up only: no dynamics."""
        q = np.asarray(q, dtype=np.float64).reshape(-1)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise ValidationError(f"q must be 7 finite joint positions, got {q}", field="q")
        for j, v in zip(self.arm_joints, q):
            p.resetJointState(self.body, j, float(v), 0.0, physicsClientId=self.client)
        self._q_cmd = q.copy()
        self._set_arm_targets(q, np.zeros(7))
        if finger_width is not None:
            s = grip.finger_position(finger_width)
            for j in self.finger_joints:
                p.resetJointState(self.body, j, s, 0.0, physicsClientId=self.client)
            self._finger_target = s
        self._set_finger_targets(self._finger_target, self._grip_speed, self._grip_force)

    def joint_state(self) -> JointState:
        """Measured arm positions (rad) and velocities (rad/s) at the simulated time (s)."""
        states = p.getJointStates(self.body, self.arm_joints, physicsClientId=self.client)
        return JointState(names=JOINT_NAMES, q=np.array([s[0] for s in states], np.float64),
                          qd=np.array([s[1] for s in states], np.float64), timestamp=self.sim_time)

    def wrist_force(self) -> np.ndarray:
        """Force (3,) N the gripper exerts on the flange in the last step (the reaction at the
        wrist joint, that joint's frame): gravity and inertia of the gripper and what it holds,
        plus any contact."""
        if self._wrist_joint is None:
            raise RuntimeError("the robot description has no flange_joint to sense the wrist force at")
        return np.array(p.getJointState(self.body, self._wrist_joint, physicsClientId=self.client)[2][:3], np.float64)

    def joint_torques(self) -> np.ndarray:
        """Motor torques (N·m) the arm applied in the last step."""
        states = p.getJointStates(self.body, self.arm_joints, physicsClientId=self.client)
        return np.array([s[3] for s in states])

    @property
    def commanded_q(self) -> np.ndarray:
        """The last arm position command (rad)."""
        return self._q_cmd.copy()

    @property
    def commanded_gripper_width(self) -> float:
        """The last gripper opening command (m, clipped to the stroke): the opening the fingers
        are driven towards, whether or not they got there."""
        return 2.0 * float(self._finger_target)

    def finger_positions(self) -> np.ndarray:
        """Left and right finger joint positions (m, half the opening each)."""
        states = p.getJointStates(self.body, self.finger_joints, physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def gripper_width(self) -> float:
        """Current opening between the pads (m)."""
        left, right = self.finger_positions()
        return grip.width_from_fingers(left, right)

    # --- arm control ---------------------------------------------------------------------------

    def _set_arm_targets(self, q: np.ndarray, qd: np.ndarray) -> None:
        p.setJointMotorControlArray(
            self.body, self.arm_joints, p.POSITION_CONTROL, targetPositions=list(map(float, q)),
            targetVelocities=list(map(float, qd)), forces=self._forces,
            positionGains=[self.position_gain] * 7, velocityGains=[self.velocity_gain] * 7,
            physicsClientId=self.client)

    def step(self, n: int = 1) -> None:
        """Advance the simulation ``n`` physics steps with the current motor targets."""
        for _ in range(int(n)):
            p.stepSimulation(physicsClientId=self.client)
        self.sim_time += int(n) * self.physics.time_step

    def step_position_targets(self, q_cmd: np.ndarray, n_substeps: int = 5, qd_cmd: np.ndarray | None = None) -> None:
        """One controller cycle: move the arm from the previous command to ``q_cmd`` (rad) over
        ``n_substeps`` physics steps (linear interpolation, like a real controller's
        interpolator), with velocity feed-forward ``qd_cmd`` (rad/s; the command difference
        over the cycle when None). At the end of the cycle the arm is at ``q_cmd`` within a few
        µrad on smooth streams. The caller runs the safety guard first."""
        q_cmd = np.asarray(q_cmd, dtype=np.float64).reshape(7)
        n = max(int(n_substeps), 1)
        period = n * self.physics.time_step
        q_prev = self._q_cmd
        qd = (q_cmd - q_prev) / period if qd_cmd is None else np.asarray(qd_cmd, dtype=np.float64).reshape(7)
        # With velocity feed-forward PyBullet's motor lands on a position target one physics
        # step early (measured: a constant lag-free offset of qd·dt), so each sub-step gets the
        # interpolated command at its start time; the arm then sits on q_cmd at the cycle's end.
        for k in range(n):
            self._set_arm_targets(q_prev + (k / n) * (q_cmd - q_prev), qd)
            p.stepSimulation(physicsClientId=self.client)
        self.sim_time += n * self.physics.time_step
        self._q_cmd = q_cmd.copy()

    def hold(self, q: np.ndarray | None = None) -> None:
        """Hold the arm at ``q`` (rad; the last command when None) with zero target velocity."""
        if q is not None:
            self._q_cmd = np.asarray(q, dtype=np.float64).reshape(7).copy()
        self._set_arm_targets(self._q_cmd, np.zeros(7))

    # --- gripper -------------------------------------------------------------------------------

    def _set_finger_targets(self, s: float, speed: float, force: float) -> None:
        for j in self.finger_joints:
            p.setJointMotorControl2(self.body, j, p.POSITION_CONTROL, targetPosition=float(s), targetVelocity=0.0,
                                    force=float(force), maxVelocity=float(speed) / 2.0, positionGain=0.5,
                                    velocityGain=1.0, physicsClientId=self.client)

    def refresh_pad_contacts(self) -> None:
        """Drop the fingers' cached contact points so the next step detects them afresh.

        The pads use friction anchors (``frictionAnchor=1``: no creep in a held grasp). Bullet
        keeps an anchored contact point, *with the world-frame normal it had when found*, for as
        long as its friction stays inside the Coulomb cone — i.e. for the whole time a block is
        held. Carrying the block turns it (a yaw of > 90° between grasp and place is common)
        while those normals stay fixed in the world, so at the place pose they can point *into*
        the block: opening then reads as deeper penetration and the contact solver holds the
        pads shut at any force (measured: stuck at the block's width with 40 and 125 N, the
        retreat then drags the block away). Re-registering each finger collider with its
        default filter (group 1, mask all, what PyBullet gives a dynamic URDF link) removes it
        from the broadphase and drops its cached manifolds; no physics step passes meanwhile,
        and the same contacts are found again, with true normals, by the next step."""
        for j in self.finger_joints:
            p.setCollisionFilterGroupMask(self.body, j, 1, 0, physicsClientId=self.client)
            p.setCollisionFilterGroupMask(self.body, j, 1, -1, physicsClientId=self.client)

    def move_gripper(self, width: float, speed: float = 0.1, force: float = 20.0, *,
                     timeout: float | None = None, width_tolerance: float = 1e-3,
                     on_step: Callable[[], None] | None = None) -> GripperResult:
        """Move the pads to an opening of ``width`` (m) at ``speed`` (m/s, pads relative to each
        other) squeezing with at most ``force`` (N); the arm holds its last command meanwhile.
        Speed and force are clipped to the 2F-140's ranges. Returns once the fingers stop:
        at the width (within ``width_tolerance`` m) or blocked (``object_detected``). The force
        stays applied afterwards, like the real gripper. ``on_step``, when given, is called after
        every physics step of the motion (an observer; it must not move the robot)."""
        width = float(np.clip(width, 0.0, grip.STROKE))
        self.refresh_pad_contacts()
        speed = float(np.clip(speed, grip.SPEED_MIN, grip.SPEED_MAX))
        force = float(np.clip(force, grip.FORCE_MIN, grip.FORCE_MAX))
        self._finger_target = grip.finger_position(width)
        self._grip_speed, self._grip_force = speed, force
        self.hold()
        self._set_finger_targets(self._finger_target, speed, force)
        start_w = self.gripper_width()
        closing = width < start_w
        dt = self.physics.time_step
        limit = timeout if timeout is not None else abs(start_w - width) / speed + 1.0
        settle = max(int(round(0.03 / dt)), 1)   # 30 ms without motion = stopped
        still = 0
        t = 0.0
        w_prev = start_w
        status = "timeout"
        while t < limit:
            self.step(1)
            t += dt
            if on_step is not None:
                on_step()
            w = self.gripper_width()
            still = still + 1 if abs(w - w_prev) < 0.002 * dt else 0   # pads slower than 2 mm/s
            w_prev = w
            if abs(w - width) <= width_tolerance and still >= settle // 3:
                status = "at_target"
                break
            # opening from a squeeze starts slowly (static friction on the pads): give it 150 ms
            if still >= settle and t > (0.02 if closing else 0.15):
                status = "contact_closing" if closing else "contact_opening"
                break
        w = self.gripper_width()
        if status != "timeout" and abs(w - width) <= width_tolerance:
            status = "at_target"
        detected = status in ("contact_closing", "contact_opening")
        log.debug("robot_sim.gripper", width=w, target=width, status=status, t=t)
        return GripperResult(width=w, object_detected=detected, status=status, duration=t)

    # --- frames --------------------------------------------------------------------------------

    def frame_pose(self, frame: str) -> np.ndarray:
        """World pose T_world_frame (4×4, m) of a robot link frame (URDF link name)."""
        i = self.link_index[frame]
        if i < 0:
            return self.T_world_base.copy()
        s = p.getLinkState(self.body, i, computeForwardKinematics=True, physicsClientId=self.client)
        return pose_from_pybullet(s[4], s[5])

    def tcp_pose(self) -> np.ndarray:
        """T_world_tcp (4×4, m): the pads' centre; z approach, y closing axis."""
        return self.frame_pose(desc.TCP)

    def flange_pose(self) -> np.ndarray:
        """T_world_flange (4×4, m)."""
        return self.frame_pose(desc.FLANGE)

    def camera_pose(self) -> np.ndarray:
        """T_world_cam (4×4, m) of the eye-in-hand camera, OpenCV axes."""
        return self.frame_pose(desc.CAMERA)

    # --- collisions ----------------------------------------------------------------------------

    def _link_name(self, index: int) -> str:
        for name, i in self.link_index.items():
            if i == index:
                return name
        return str(index)

    def contacts(self, other_body: int | None = None) -> list[Contact]:
        """Contacts of the robot found by the last physics step (with ``other_body`` only, or
        with anything when None; self-contacts are not reported)."""
        kw = {} if other_body is None else {"bodyB": int(other_body)}
        pts = p.getContactPoints(bodyA=self.body, physicsClientId=self.client, **kw)
        return [Contact(link=self._link_name(c[3]), body=c[2], other_link=c[4], distance=c[8],
                        position=np.array(c[5]), normal_force=c[9]) for c in pts if c[2] != self.body]

    def closest_points(self, other_body: int, max_distance: float = 0.0) -> list[Contact]:
        """Robot points within ``max_distance`` (m) of ``other_body`` at the current state
        (no stepping needed); ``distance`` < 0 means penetration."""
        pts = p.getClosestPoints(self.body, int(other_body), float(max_distance), physicsClientId=self.client)
        return [Contact(link=self._link_name(c[3]), body=c[2], other_link=c[4], distance=c[8],
                        position=np.array(c[5]), normal_force=0.0) for c in pts]

    def in_collision(self, other_bodies: list[int] | None = None, *, margin: float = 0.0,
                     ignore_links: tuple[str, ...] = ()) -> bool:
        """True when any robot link is closer than ``margin`` (m) to one of ``other_bodies``
        (every other body in the world when None). Links named in ``ignore_links`` (e.g. the
        fingers while holding a block) are skipped."""
        if other_bodies is None:
            n = p.getNumBodies(physicsClientId=self.client)
            other_bodies = [p.getBodyUniqueId(i, physicsClientId=self.client) for i in range(n)]
        for b in other_bodies:
            if b == self.body:
                continue
            for c in self.closest_points(b, margin):
                if c.link not in ignore_links and c.distance < margin:
                    return True
        return False

    def self_collision_pairs(self) -> list[tuple[int, int]]:
        """Link index pairs checked by :meth:`self_collision`: links with collision shapes that
        are neither in the same rigid group (link 7 + flange + gripper + camera) nor adjacent."""
        hand = {self.link_index[n] for n in (desc.LINK_7, desc.FLANGE, desc.GRIPPER_BODY, desc.CAMERA,
                                             *desc.FINGER_LINKS)}
        arm = [-1] + self.arm_joints[:-1]
        links = arm + sorted(hand)
        pairs = []
        for a_i, a in enumerate(links):
            for b in links[a_i + 1:]:
                if a in hand and b in hand:
                    continue
                if a in arm and b in arm and abs(arm.index(a) - arm.index(b)) < 2:
                    continue
                if a == self.arm_joints[5] and b in hand:  # link 6 carries the hand: adjacent
                    if b == self.link_index[desc.LINK_7]:
                        continue
                pairs.append((a, b))
        return pairs

    def self_collision(self, margin: float = 0.0) -> bool:
        """True when two non-adjacent robot links are closer than ``margin`` (m)."""
        for a, b in self.self_collision_pairs():
            pts = p.getClosestPoints(self.body, self.body, float(margin), linkIndexA=a, linkIndexB=b,
                                     physicsClientId=self.client)
            if any(c[8] < margin for c in pts):
                return True
        return False
