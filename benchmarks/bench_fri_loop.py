"""Does the FRI loop keep time while the cell thinks? Missed replies and reply latency at 5 ms
while this process runs grounding (mdetr, RGB-D), pose (lanpose) and grasp + motion planning
(pinocchio, TOPP-RA) back to back, side by side:

* ``process``: the product, :class:`FriClient` (the loop in its own process);
* ``thread``: the same :class:`FriLoop` on a thread of this process (sharing the interpreter
  lock with the perception and planning work), as the client ran before it had a process.

For each, a Sunrise emulator runs in a separate process (``cell emulate sunrise``, kinematic
plant, strict quality, SCHED_FIFO where allowed, overlay started automatically) for
``--seconds``; its statistics are the figures (missed = expected replies that did not arrive
within the period; QUALITY = overlay aborts for bad connection quality). The client is started
before the emulator and stopped after it, so the emulator's whole run is covered.

    python benchmarks/bench_fri_loop.py [--seconds 60] [--variants process,thread] [--repeats 1]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import threading
import time

import numpy as np


CELL = [sys.executable, "-c", "import sys; from cell.core.cli.main import main; sys.exit(main())"]


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


class Workload:
    """Grounding, pose and planning of simulated scenes, back to back, in this process."""

    def __init__(self, threads: int) -> None:
        import torch

        from cell.plugins.grounding.mdetr.config import MdetrConfig
        from cell.plugins.grounding.mdetr.grounder import MdetrGrounder
        from cell.plugins.hardware.pybullet.driver import PyBulletDriver
        from cell.plugins.hardware.pybullet.oracle import PyBulletOracle
        from cell.plugins.motion.pinocchio.plugin import PinocchioGraspPlanner, PinocchioMotionPlanner
        from cell.plugins.pose.lanpose.config import LanPoseConfig
        from cell.plugins.pose.lanpose.estimator import LanPoseEstimator

        torch.set_num_threads(threads)
        self.drv = PyBulletDriver()
        self.drv.setup()
        self.oracle = PyBulletOracle(self.drv)
        self.grounder = MdetrGrounder(MdetrConfig(num_threads=threads))
        self.grounder.setup()
        self.pose = LanPoseEstimator(LanPoseConfig())
        self.pose.setup()
        self.gp, self.mp = PinocchioGraspPlanner(), PinocchioMotionPlanner()
        self.gp.setup()
        self.mp.setup()
        self.counts = {"episodes": 0, "grounded": 0, "posed": 0, "planned": 0}

    def one(self, seed: int) -> None:
        from cell.core.data import GraspRequest, MotionRequest
        from cell.core.errors import CellError
        self.oracle.reset(seed)
        obs = self.drv.capture()
        text = self.oracle.task.instruction
        self.counts["episodes"] += 1
        try:
            g = self.grounder.ground(obs, text)
            self.counts["grounded"] += 1
            poses = self.pose.estimate(obs, g, text)
            self.counts["posed"] += 1
            req = GraspRequest(obs, g, poses)
            grasp = self.gp.plan_grasp(req)
            self.mp.plan_motion(MotionRequest(self.drv.joint_state(), grasp, req))
            self.counts["planned"] += 1
        except CellError:
            pass

    def close(self) -> None:
        self.drv.close()


def _start_client(variant: str, port: int):  # type: ignore[no-untyped-def]
    from cell.core.robot.limits import iiwa14_limits
    from cell.core.safety.guard import SafetyGuard
    from cell.plugins.hardware.iiwa.client import FriClient, FriClientConfig
    cfg = FriClientConfig(port=port, receive_timeout=2.0, connect_timeout=60.0, realtime_priority=20)
    guard = SafetyGuard(iiwa14_limits())
    if variant == "process":
        return FriClient(cfg, guard).start()
    return ThreadLoop(cfg, guard).start()


class ThreadLoop:
    """The peer: the product's FriLoop on a thread of this process (gc left as it is)."""

    def __init__(self, cfg, guard) -> None:  # type: ignore[no-untyped-def]
        from cell.plugins.hardware.iiwa.link import Layout, SharedLink
        from cell.plugins.hardware.iiwa.loop import FriLoop, LoopSettings
        from cell.plugins.hardware.iiwa.streamer import JointStreamer
        self.link = SharedLink(Layout(n=7, capacity=16, window=cfg.latency_window), create=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((cfg.bind_host, cfg.port))
        self.sock.setblocking(False)
        self.r, self.w = os.pipe()
        self.loop = FriLoop(self.sock, self.r, self.link, JointStreamer(guard),
                            LoopSettings(cfg.controller_host, None, cfg.receive_timeout, cfg.connect_timeout))
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        from cell.plugins.hardware.iiwa.client import set_realtime
        set_realtime(20, "fri-thread")
        try:
            self.loop._loop()
        except Exception as exc:  # noqa: BLE001
            print(f"thread loop failed: {exc}", file=sys.stderr)

    def start(self) -> "ThreadLoop":
        self.thread.start()
        return self

    def timing(self) -> dict[str, float]:
        from cell.plugins.hardware.iiwa.link import I
        n = min(int(self.link.i[I.N_TIMING]), self.link.proc.shape[0])
        a = np.array(self.link.proc[:n]) * 1e3
        return {"processing_p50_ms": float(np.percentile(a, 50)), "processing_p99_ms": float(np.percentile(a, 99))}

    def stop(self) -> None:
        os.close(self.w)
        self.thread.join(5.0)
        os.close(self.r)
        self.sock.close()
        self.link.close()


def run_variant(variant: str, seconds: float, work: Workload, seed0: int) -> dict:
    port = _free_port()
    client = _start_client(variant, port)
    emu = subprocess.Popen([*CELL, "--plugins", "iiwa", "--log-level", "warning", "emulate",
                            "sunrise", "--plant", "kinematic", "--port", str(port), "--seconds", str(seconds),
                            "--quality", "strict", "--rt-priority", "30", "--json"],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    assert emu.stdout is not None
    ready = json.loads(emu.stdout.readline())
    seed = seed0
    t0 = time.monotonic()
    before = dict(work.counts)
    while emu.poll() is None:
        work.one(seed)
        seed += 1
    lines = [json.loads(x) for x in emu.stdout.read().splitlines() if x.strip().startswith("{")]
    stopped = next((x for x in lines if x.get("event") == "stopped"), {})
    timing = client.timing()
    client.stop()
    done = {k: work.counts[k] - before[k] for k in work.counts}
    return {"variant": variant, "seconds": round(time.monotonic() - t0, 1), "fri": ready.get("fri"),
            "sent": stopped.get("sent"), "replies": stopped.get("replies"), "missed": stopped.get("missed"),
            "late": stopped.get("late"), "quality_aborts": (stopped.get("errors") or {}).get("QUALITY", 0),
            "errors": stopped.get("errors"), "reply_latency_ms": stopped.get("latency"),
            "emulator_overruns": stopped.get("overruns"),
            "client_processing_ms": {k: round(v, 3) for k, v in timing.items() if k.startswith("processing")},
            "work_done": done}


def main() -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--variants", default="process,thread")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2, help="torch threads of the perception work")
    ap.add_argument("--out", default="", help="also write the results (JSON) here")
    args = ap.parse_args()
    from cell.core.logs import configure_logging
    configure_logging(level="warning")
    work = Workload(args.threads)
    for s in range(2):  # warm up the networks and the planner
        work.one(1000 + s)
    results = []
    try:
        for r in range(args.repeats):
            for v in args.variants.split(","):
                res = run_variant(v.strip(), args.seconds, work, seed0=100 * r + 1)
                res["repeat"] = r
                print(json.dumps(res), flush=True)
                results.append(res)
    finally:
        work.close()
    summary = {}
    for v in args.variants.split(","):
        rs = [x for x in results if x["variant"] == v.strip()]
        summary[v.strip()] = {"missed_median": float(np.median([x["missed"] for x in rs])),
                              "sent_median": float(np.median([x["sent"] for x in rs])),
                              "quality_aborts": sum(x["quality_aborts"] for x in rs),
                              "latency_p50_ms_median": float(np.median([x["reply_latency_ms"]["p50_ms"] for x in rs])),
                              "latency_p99_ms_median": float(np.median([x["reply_latency_ms"]["p99_ms"] for x in rs]))}
    out = {"seconds": args.seconds, "repeats": args.repeats, "load_end": os.getloadavg(), "summary": summary}
    print(json.dumps(out), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"runs": results, **out}, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
