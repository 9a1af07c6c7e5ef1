"""The planning robot model: the project URDF in Pinocchio (fingers locked), the project's
limit table, and the flange / TCP frames.

Frames (metres): the world frame of planning is the robot base frame ``iiwa_link_0`` (the
simulated cell puts the base at the world origin). ``tcp``: z = approach, y = closing axis.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from cell.core.data import JointLimits
from cell.core.robot import description as desc
from cell.core.robot.kinematics import load_pinocchio_model
from cell.core.robot.limits import JOINT_NAMES, iiwa14_limits


@dataclass
class RobotModel:
    """A Pinocchio model of the arm with the project's limits written into it.

    ``model`` / ``data``: 7-dof Pinocchio model (fingers locked open) and its data.
    ``limits``: the project's iiwa 14 limit table. ``tcp_id`` / ``flange_id``: frame ids.
    """

    model: pin.Model
    data: pin.Data
    limits: JointLimits
    tcp_id: int
    flange_id: int
    frame_ids: dict[str, int] = field(default_factory=dict)
    T_flange_cam: np.ndarray | None = None
    """The hand-eye transform the model was built with (None: the default mount)."""
    _shapes: tuple | None = field(default=None, repr=False)

    def link_shapes(self) -> tuple:
        """The robot's convex collision shapes
        (:func:`cell.plugins.motion.pinocchio.link_geometry.load_link_shapes`), loaded once."""
        if self._shapes is None:
            from cell.plugins.motion.pinocchio.link_geometry import load_link_shapes

            self._shapes = load_link_shapes(self.T_flange_cam)
        return self._shapes

    @property
    def nq(self) -> int:
        """Number of arm joints (7)."""
        return int(self.model.nq)

    def fk(self, q: np.ndarray, frame: str = desc.TCP) -> np.ndarray:
        """Pose ``T_world_frame`` (4×4, m) of ``frame`` at joints ``q`` (rad)."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=np.float64))
        return np.array(self.data.oMf[self.frame_id(frame)].homogeneous)

    def fk_all(self, q: np.ndarray) -> None:
        """Update every frame placement in :attr:`data` for ``q`` (rad)."""
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=np.float64))

    def placement(self, frame: str) -> np.ndarray:
        """``T_world_frame`` (4×4, m) from the last :meth:`fk_all` / :meth:`fk` call."""
        return np.array(self.data.oMf[self.frame_id(frame)].homogeneous)

    def frame_id(self, frame: str) -> int:
        """Pinocchio frame id of ``frame`` (cached)."""
        fid = self.frame_ids.get(frame)
        if fid is None:
            fid = int(self.model.getFrameId(frame))
            if fid >= self.model.nframes:
                raise KeyError(f"no frame {frame!r} in the robot model")
            self.frame_ids[frame] = fid
        return fid

    def tcp_jacobian(self, q: np.ndarray) -> np.ndarray:
        """6×7 TCP Jacobian in LOCAL_WORLD_ALIGNED (linear m/rad on top, angular below)."""
        pin.computeJointJacobians(self.model, self.data, np.asarray(q, dtype=np.float64))
        pin.updateFramePlacements(self.model, self.data)
        return np.array(pin.getFrameJacobian(self.model, self.data, self.tcp_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED))

    def manipulability(self, q: np.ndarray) -> float:
        """Yoshikawa manipulability sqrt(det(J Jᵀ)) of the TCP Jacobian at ``q`` (rad)."""
        J = self.tcp_jacobian(q)
        return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))

    def limit_distance(self, q: np.ndarray) -> float:
        """Smallest normalised distance of ``q`` (rad) to a position limit, in [0, 0.5]:
        min over joints of min(q − lo, hi − q) / (hi − lo)."""
        lo, hi = self.limits.lower, self.limits.upper
        return float(np.min(np.minimum(q - lo, hi - q) / (hi - lo)))

    def within_limits(self, q: np.ndarray, margin: float = 0.0) -> bool:
        """True when every joint is inside its limits less ``margin`` (rad)."""
        return bool(np.all(q >= self.limits.lower + margin) and np.all(q <= self.limits.upper - margin))


def load_robot_model(T_flange_cam: np.ndarray | None = None, finger_width: float = 0.14) -> RobotModel:
    """Build the planning model from the project URDF (``T_flange_cam``: hand-eye transform,
    4×4 m, default mount) and write the project's limit table into it (never the URDF's)."""
    model = load_pinocchio_model(T_flange_cam, lock_fingers=True, finger_width=finger_width)
    names = tuple(model.names[1:])
    if names != JOINT_NAMES:
        raise RuntimeError(f"unexpected joint order {names}, expected {JOINT_NAMES}")
    lim = iiwa14_limits()
    model.lowerPositionLimit = np.array(lim.lower, dtype=np.float64)
    model.upperPositionLimit = np.array(lim.upper, dtype=np.float64)
    model.velocityLimit = np.array(lim.velocity, dtype=np.float64)
    data = model.createData()
    rm = RobotModel(model=model, data=data, limits=lim, tcp_id=int(model.getFrameId(desc.TCP)),
                    flange_id=int(model.getFrameId(desc.FLANGE)), T_flange_cam=T_flange_cam)
    return rm
