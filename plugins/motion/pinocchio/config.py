"""The shared config of the ``pinocchio`` grasp and motion stages (section ``[pinocchio]``)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PinocchioConfig:
    """Options of the ``pinocchio`` plugin (SI units).

    Timing: ``velocity_scale`` / ``acceleration_scale`` — fractions of the iiwa limit table
    TOPP-RA may use (default 50 %); ``approach_speed_scale`` — extra velocity scale of the slow
    final approach; ``control_period`` — sample period of the trajectories (s).
    IK: ``ik_solver`` (``daqp`` or ``quadprog``), ``ik_pos_tol`` (m), ``ik_rot_tol_deg``,
    ``ik_limit_margin`` (rad kept clear of the joint limits).
    Grasp: ``open_margin`` — opening beyond the block's width (m); ``grip_force`` (N);
    ``grip_speed`` (m/s); ``tip_clearance`` — finger tips above the support plane / base top
    (m); ``min_contact`` — pad contact length along the approach (m); ``max_candidates`` —
    feasible grasps collected before ranking; ``side_grasps`` — also try horizontal approaches.
    Motion: ``pregrasp_offset`` / ``lift_height`` / ``preplace_offset`` / ``retreat_distance``
    (m); ``release_height`` (m above the assembly pose where the block is let go);
    ``cartesian_step`` — IK step along straight segments (m); ``collision_margin`` (m).
    Guarded insertion (insert, combine): the final approach stops ``insert_hover`` (m) above
    the point where the block enters the base and goes on as a guarded move (at
    ``insert_speed_scale`` of the velocity limits, like ``approach_speed_scale``) that stops when the
    wrist force changes by ``contact_force`` (N); a stop more than ``arrival_tolerance`` (m)
    short of the release pose is a jam, after which up to ``search_tries`` insertions shifted
    by multiples of ``search_step`` (m) across the fit and turned by multiples of
    ``search_turn_deg`` about the insertion axis are tried (:mod:`.insertion`).
    """

    velocity_scale: float = 0.5
    acceleration_scale: float = 0.5
    approach_speed_scale: float = 0.3
    control_period: float = 0.005
    ik_solver: str = "daqp"
    ik_pos_tol: float = 1e-3
    ik_rot_tol_deg: float = 0.5
    ik_limit_margin: float = 0.04
    open_margin: float = 0.016
    grip_force: float = 40.0
    grip_speed: float = 0.1
    tip_clearance: float = 0.006
    min_contact: float = 0.010
    max_candidates: int = 4
    side_grasps: bool = True
    pregrasp_offset: float = 0.10
    lift_height: float = 0.10
    preplace_offset: float = 0.08
    side_preplace_offset: float = 0.012
    retreat_distance: float = 0.08
    release_height: float = 0.002
    cartesian_step: float = 0.01
    collision_margin: float = 0.003
    insert_hover: float = 0.005
    insert_speed_scale: float = 0.1
    contact_force: float = 10.0
    arrival_tolerance: float = 0.0015
    search_step: float = 0.001
    search_turn_deg: float = 3.0
    search_tries: int = 24

    def __post_init__(self) -> None:
        from cell.core.errors import ConfigError

        for name in ("velocity_scale", "acceleration_scale", "approach_speed_scale", "insert_speed_scale"):
            v = getattr(self, name)
            if not 0.0 < v <= 1.0:
                raise ConfigError(f"[pinocchio] {name} must be in (0, 1], got {v}")
        if self.ik_solver not in ("daqp", "quadprog"):
            raise ConfigError(f"[pinocchio] ik_solver must be 'daqp' or 'quadprog', got {self.ik_solver!r}")
        for name in ("insert_hover", "contact_force", "arrival_tolerance", "search_step", "search_turn_deg"):
            if not getattr(self, name) >= 0.0:
                raise ConfigError(f"[pinocchio] {name} must be ≥ 0, got {getattr(self, name)}")
        if self.search_tries < 0:
            raise ConfigError(f"[pinocchio] search_tries must be ≥ 0, got {self.search_tries}")
        if self.control_period <= 0 or self.cartesian_step <= 0:
            raise ConfigError("[pinocchio] control_period and cartesian_step must be positive")
