"""Two-process episodes on the FRI arm: ``cell emulate sunrise --plant pybullet`` (strict quality
by default) in one process, ``cell run --plugins oracle-grounding,oracle-pose,iiwa`` episodes
one after another in fresh processes against it. Each seed also runs with the simulated
``pybullet`` driver (``--peer``), so failures that are the planner's (no feasible grasp) are
told apart from the arm's. Prints one JSON line per episode and a summary: successes; overlay aborts for connection quality *while the episode's client runs*
(read from the client's own log: COMMANDING_ACTIVE left with a quality below GOOD); and the
emulator's totals over the whole run, which also count the cycles before each episode's client
binds its port and the abort that follows each client's exit (a controller cannot tell a
client that finished from one that died).

    python benchmarks/bench_fri_episodes.py [--episodes 20] [--seed 1] [--quality strict]
        [--plugins oracle-grounding,oracle-pose,iiwa] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import select
import socket
import subprocess
import sys
import time

import numpy as np

_STATE = re.compile(r"fri session state\s+new=(?P<new>\w+) old=(?P<old>\w+) quality=(?P<quality>\w+)")
CELL = [sys.executable, "-c", "import sys; from cell.core.cli.main import main; sys.exit(main())"]


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def main() -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--quality", default="strict", choices=("strict", "tolerant", "simulation"))
    ap.add_argument("--plugins", default="oracle-grounding,oracle-pose,iiwa")
    ap.add_argument("--rt-priority", type=int, default=20)
    ap.add_argument("--peer", default="oracle-grounding,oracle-pose,pybullet",
                    help="the same seed with these plugins, side by side ('' = none): the FRI path should "
                         "succeed wherever the simulated driver does")
    ap.add_argument("--out", default="")
    args = ap.parse_args()
    port = _free_udp_port()
    emu = subprocess.Popen([*CELL, "--plugins", "iiwa", "emulate", "sunrise", "--plant", "pybullet", "--port", str(port),
                            "--sim-port", "0", "--gripper-port", "0", "--quality", args.quality, "--rt-priority",
                            str(args.rt_priority), "--json"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                           text=True)
    assert emu.stdout is not None
    if not select.select([emu.stdout], [], [], 120.0)[0]:
        emu.kill()
        raise SystemExit("the emulator did not announce itself")
    ready = json.loads(emu.stdout.readline())
    sim_port = ready["sim_service"]["port"]
    rows = []
    try:
        for k in range(args.episodes):
            seed = args.seed + k
            t0 = time.monotonic()
            p = subprocess.run([*CELL, "-v", "run", "--plugins", args.plugins, "--seed", str(seed), "--json",
                                "--set", f"iiwa.port={port}", "--set", f"iiwa.sim_port={sim_port}",
                                "--set", f"iiwa.realtime_priority={args.rt_priority}"],
                               capture_output=True, text=True, timeout=900)
            lines = [x for x in p.stdout.splitlines() if x.startswith("{")]
            res = json.loads(lines[-1]) if lines else {"success": False, "error": p.stderr[-500:]}
            ends = [m.groupdict() for m in _STATE.finditer(p.stderr)]
            qa = sum(1 for e in ends if e["old"] == "COMMANDING_ACTIVE" and e["quality"] in ("POOR", "FAIR"))
            row = {"seed": seed, "rc": p.returncode, "success": bool(res.get("success")), "quality_aborts": qa,
                   "overlay_ends": sum(1 for e in ends if e["old"] == "COMMANDING_ACTIVE"),
                   "failure_stage": res.get("failure_stage"), "error": res.get("error"),
                   "assembly_error_mm": res.get("assembly_error_mm"), "seconds": round(time.monotonic() - t0, 1)}
            if args.peer:
                q = subprocess.run([*CELL, "run", "--plugins", args.peer, "--seed", str(seed), "--json"],
                                   capture_output=True, text=True, timeout=900)
                pl = [x for x in q.stdout.splitlines() if x.startswith("{")]
                pres = json.loads(pl[-1]) if pl else {}
                row["peer_success"] = bool(pres.get("success"))
                row["peer_failure_stage"] = pres.get("failure_stage")
            print(json.dumps(row), flush=True)
            rows.append(row)
    finally:
        emu.send_signal(2)
        try:
            out, _ = emu.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            emu.kill()
            out, _ = emu.communicate()
    stopped = next((json.loads(x) for x in reversed(out.splitlines()) if x.startswith("{")), {})
    summary = {"episodes": len(rows), "success": sum(r["success"] for r in rows), "plugins": args.plugins,
               "peer": args.peer or None, "peer_success": sum(r.get("peer_success", False) for r in rows),
               "success_where_peer_succeeded": sum(r["success"] for r in rows if r.get("peer_success")),
               "failed_at_execute": sum(r["failure_stage"] == "execute" for r in rows),
               "quality": args.quality, "emulator_sent": stopped.get("sent"), "emulator_missed": stopped.get("missed"),
               "emulator_late": stopped.get("late"), "emulator_errors": stopped.get("errors"),
               "quality_aborts_during_episodes": sum(r["quality_aborts"] for r in rows),
               "emulator_quality_aborts": (stopped.get("errors") or {}).get("QUALITY", 0),
               "reply_latency_ms": stopped.get("latency"), "emulator_overruns": stopped.get("overruns"),
               "episode_seconds_median": float(np.median([r["seconds"] for r in rows])) if rows else None,
               "load_end": os.getloadavg()}
    print(json.dumps(summary), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"episodes": rows, "summary": summary}, f, indent=1)
    return 0 if summary["success"] == len(rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
