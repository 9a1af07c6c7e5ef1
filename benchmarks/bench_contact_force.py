"""What the wrist force sensor feels during each plan step of simulated episodes, beside the
joint tracking error: the signal the guarded insertion stops on (docs/motion.md).

The PyBullet joint force/torque sensor on the fixed ``flange_joint`` (between link 7 and the
gripper, ``RobotSim.wrist_force``) stands in for a wrist F/T sensor, or for the iiwa's
external-torque estimate on the real arm. Per executed trajectory (guarded or not) it prints
the largest change of the force (N) from the step's start, when it first exceeds
``--threshold``, and the largest joint tracking error (rad).

    python benchmarks/bench_contact_force.py --seed 0 --episodes 27,11 [--plugins mdetr,lanpose,pybullet]
        [--set pybullet.sensor=d435i] [--threshold 15]

Episode ``i`` of a run starting at ``--seed`` (the numbering of ``cell eval episodes``). Prints
one JSON object per episode: its outcome and, per step, ``max_dF_N``, ``first_over_at`` (the
control cycle, of ``cycles``) and ``max_tracking_rad``.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np


def _instrument(threshold: float, steps: list[dict[str, Any]]) -> None:
    from cell.plugins.hardware.pybullet import driver as drv

    plain = drv.PyBulletDriver._stream  # both execute and execute_guarded stream through it

    def stream(self, trajectory, max_force):  # type: ignore[no-untyped-def]
        robot = self.world.robot
        f0 = robot.wrist_force()
        df: list[float] = []
        track: list[float] = []

        def listen(_d) -> None:  # type: ignore[no-untyped-def]
            df.append(float(np.linalg.norm(robot.wrist_force() - f0)))
            track.append(float(np.abs(robot.joint_state().q - robot.commanded_q).max()))

        self.step_listeners.append(listen)
        try:
            return plain(self, trajectory, max_force)
        finally:
            self.step_listeners.remove(listen)
            a = np.array(df)
            over = np.nonzero(a > threshold)[0] if a.size else np.array([], int)
            steps.append({"step": self.current_step, "guarded": max_force is not None, "cycles": int(a.size),
                          "max_dF_N": round(float(a.max()), 2) if a.size else None,
                          "first_over_at": int(over[0]) if over.size else None,
                          "max_tracking_rad": round(max(track), 5) if track else None})

    drv.PyBulletDriver._stream = stream  # type: ignore[method-assign]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episodes", required=True, help="episode indices, comma-separated")
    ap.add_argument("--plugins", default="mdetr,lanpose,pybullet")
    ap.add_argument("--set", dest="sets", action="append", default=[])
    ap.add_argument("--threshold", type=float, default=15.0, help="N of force change to report")
    a = ap.parse_args()
    import os

    from cell.core.logs import configure_logging

    configure_logging(level="error")
    stdout = os.dup(1)
    os.dup2(2, 1)  # PyBullet prints from C on stdout: keep it for the results
    try:
        steps: list[dict[str, Any]] = []
        _instrument(a.threshold, steps)
        from cell.core.cli.eval_cmd import run_episodes

        results = []
        for idx in (int(x) for x in a.episodes.split(",") if x.strip()):
            steps.clear()
            row = run_episodes(a.plugins, idx + 1, a.seed, indices=[idx], progress=False, sets=a.sets)[0]
            out = {k: row.get(k) for k in ("seed", "target_type", "base_type", "action", "success", "error")}
            out["steps"] = list(steps)
            results.append(out)
    finally:
        sys.stdout.flush()
        os.dup2(stdout, 1)
        os.close(stdout)
    for out in results:
        sys.stdout.write(json.dumps(out) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
