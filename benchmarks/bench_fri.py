"""FRI figures: codec speed (median µs per message) and a loopback run of the Sunrise emulator
against the FRI client at a 5 ms period (missed replies, reply latency p50 / p99 / max).

    python benchmarks/bench_fri.py                  # codec + 60 s loopback, emulator in its own process
    python benchmarks/bench_fri.py --seconds 10 --mode threads --rt-priority 20

The latency is the controller's view: emulator send → reply received (loopback UDP, two
processes by default). Results depend on machine load; report `uptime` with them.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

import numpy as np


def _median_us(fn, n: int = 5000, reps: int = 9) -> float:
    runs = []
    for _ in range(reps):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        runs.append((time.perf_counter() - t) / n * 1e6)
    return statistics.median(runs)


def codec_figures() -> dict:
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
    from test_fri_codec import Q, _cmd, monitoring_467

    from cell.plugins.hardware.iiwa import codec
    m = codec.encode_monitoring(monitoring_467())
    cmd = _cmd()
    enc = codec.PositionCommandEncoder()
    return {"monitoring_bytes": len(m),
            "decode_monitoring_us": _median_us(lambda: codec.decode_monitoring(m)),
            "encode_position_command_template_us": _median_us(lambda: enc.encode(5, 300, Q)),
            "encode_position_command_generic_us": _median_us(lambda: codec.encode_command(cmd), n=2000),
            "decode_command_us": _median_us(lambda: codec.decode_command(enc.encode(5, 300, Q)), n=2000),
            "encode_monitoring_generic_us": _median_us(lambda: codec.encode_monitoring(monitoring_467()), n=500)}


def loopback_figures(seconds: float, mode: str, rt: int | None) -> dict:
    from cell.core.robot.limits import iiwa14_limits
    from cell.core.safety.guard import SafetyGuard
    from cell.plugins.hardware.iiwa.client import FriClient, FriClientConfig
    client = FriClient(FriClientConfig(port=0, receive_timeout=1.0, realtime_priority=rt),
                       SafetyGuard(iiwa14_limits())).start()
    port = client.address[1]
    if mode == "processes":
        cmd = [sys.executable, "-m", "cell.core.cli.main", "--plugins", "iiwa", "emulate", "sunrise", "--port",
               str(port), "--seconds", str(seconds), "--json"] + (["--rt-priority", str(rt)] if rt else [])
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds + 60)
        client.stop()
        stats = json.loads(out.stdout.strip().splitlines()[-1])
    else:
        from cell.plugins.hardware.iiwa.emulator import EmulatorConfig, SunriseEmulator
        emu = SunriseEmulator(EmulatorConfig(client_port=port, auto_overlay=True, restart_overlay=True,
                                             realtime_priority=rt)).start()
        time.sleep(seconds)
        emu.close()
        client.stop()
        st = emu.stats
        stats = {"sent": st.sent, "replies": st.replies, "missed": st.missed, "late": st.late, "overruns": st.overruns,
                 "errors": st.errors, "latency": st.latency_percentiles(), "state": emu.state.name}
    stats["client_timing"] = client.timing()
    stats["client_counters"] = vars(client.session.counters)
    return stats


def main() -> None:
    import logging

    import structlog
    structlog.configure(wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--mode", choices=("processes", "threads"), default="processes")
    ap.add_argument("--rt-priority", type=int, default=0, help="SCHED_FIFO priority for both sides (0 = off)")
    ap.add_argument("--skip-loopback", action="store_true")
    args = ap.parse_args()
    res = {"load_average": os.getloadavg(), "cpus": os.cpu_count(), "codec": codec_figures()}
    if not args.skip_loopback:
        res["loopback"] = loopback_figures(args.seconds, args.mode, args.rt_priority or None)
        res["loopback"]["mode"] = args.mode
        res["loopback"]["seconds"] = args.seconds
    res["load_average_after"] = os.getloadavg()
    print(json.dumps(res, indent=2, default=lambda o: o.tolist() if isinstance(o, np.ndarray) else str(o)))


if __name__ == "__main__":
    main()
