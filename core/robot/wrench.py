"""The wrist wrench and the joint torques it causes: how an arm without a wrist force sensor
feels contact.

The LBR iiwa measures torque in every joint; FRI reports ``externalTorque``, the part not
explained by its dynamic model (gravity and inertia of the arm and of the configured load), in
N·m per joint. A wrench ``w = (f, m)`` at the flange (world-aligned, N and N·m) causes the joint
torques ``τ = J(q)ᵀ w``, with ``J`` the flange's 6×7 Jacobian in the world-aligned frame; the
wrench that explains measured torques best is the least-squares ``w = (Jᵀ)⁺ τ`` (7 torques, 6
unknowns). A guarded move watches the change of ``f`` from the step's start, so a constant
error of the load model cancels.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pinocchio as pin

from cell.core.robot.description import FLANGE


class WristWrench:
    """Converts between joint torques (N·m, 7) and the flange wrench (world-aligned, N, N·m)
    for the arm model of :func:`cell.core.robot.kinematics.load_pinocchio_model`."""

    def __init__(self, model: pin.Model | None = None) -> None:
        from cell.core.robot.kinematics import load_pinocchio_model

        self.model = model if model is not None else load_pinocchio_model()
        self.data = self.model.createData()
        self.frame = self.model.getFrameId(FLANGE)

    def jacobian(self, q: npt.ArrayLike) -> np.ndarray:
        """The flange Jacobian (6×7: linear rows first; world-aligned) at ``q`` (rad)."""
        q = np.asarray(q, dtype=np.float64)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return np.array(pin.getFrameJacobian(self.model, self.data, self.frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED))

    def torques(self, q: npt.ArrayLike, wrench: npt.ArrayLike) -> np.ndarray:
        """Joint torques (7, N·m) that the flange wrench (6, or a force (3,)) causes at ``q``."""
        w = np.zeros(6)
        given = np.asarray(wrench, dtype=np.float64)
        w[: len(given)] = given
        return self.jacobian(q).T @ w

    def torques_from_flange_force(self, q: npt.ArrayLike, force_flange: npt.ArrayLike) -> np.ndarray:
        """Joint torques (7, N·m) that a force (3, N) given in the flange's own frame causes at
        ``q``: one kinematics pass for the Jacobian and the flange's orientation."""
        J = self.jacobian(q)
        R = self.data.oMf[self.frame].rotation
        return J[:3].T @ (R @ np.asarray(force_flange, dtype=np.float64))

    def wrench(self, q: npt.ArrayLike, tau: npt.ArrayLike) -> np.ndarray:
        """The flange wrench (6: force N, then moment N·m) that best explains the joint torques
        ``tau`` (7, N·m) at ``q``: least squares through the transposed Jacobian."""
        J = self.jacobian(q)
        return np.linalg.lstsq(J.T, np.asarray(tau, dtype=np.float64), rcond=None)[0]

    def force(self, q: npt.ArrayLike, tau: npt.ArrayLike) -> np.ndarray:
        """The force part (3, N, world-aligned) of :meth:`wrench`."""
        return self.wrench(q, tau)[:3]
