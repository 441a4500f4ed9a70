"""Benchmark tauctl export: an LCM log of telemetry_t converted to MCAP, events per second.

The log is made here: one params_t and N telemetry_t as the simulated driver publishes them
(two encoders: 4 measured values, 1 delayed, 4 plant states; u_raw NaN in every 7th message, as
the CAN bridge writes it), plus one event on a foreign channel. Writes
``{"mcap": {...}}`` for scripts/merge_bench.py: wall and CPU time of export_mcap alone (the
interpreter's start-up excluded), events per wall and per CPU second, sizes, the 1-minute load.
"""

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "host"))

from tauctl import lcm_types as T  # noqa: E402
from tauctl.lcm_log import LogWriter  # noqa: E402
from tauctl.mcap_export import export_mcap  # noqa: E402


def make_log(path: Path, n: int) -> None:
    p = T.params_t()
    p.scenario, p.controller, p.rate_hz, p.decimation, p.speed = "bench", "pd", 10000.0, 1, 1.0
    p.n_gains, p.gain_names, p.gain_values = 2, ["kp", "kd"], [1000.0, 100.0]
    p.n_measured, p.measured_names = 4, ["x1", "x1_dot", "x2", "x2_dot"]
    m = T.telemetry_t()
    m.n_measured, m.n_delayed, m.n_plant = 4, 1, 4
    with LogWriter(path, overwrite=True) as w:
        w.write_event(1_700_000_000_000_000, T.CHANNEL_PARAMS, p.encode())
        for k in range(n):
            t = k * 1e-4
            m.utime, m.tick, m.sequence = 100 * k, k, k
            m.wall_utime = 1_700_000_000_000_000 + 100 * k
            x = 0.01 * (1 - math.exp(-3 * t) * math.cos(40 * t))
            m.setpoint = 0.01
            m.measured = [x, 0.4 * math.sin(40 * t), 0.99 * x, 0.39 * math.sin(40 * t)]
            m.delayed = [-1000 * x]
            m.plant = [x, 0.4 * math.sin(40 * t), 0.99 * x, 0.39 * math.sin(40 * t)]
            m.u_raw = math.nan if k % 7 == 0 else -1000 * x
            m.u_sat, m.u_q31, m.status, m.state = -1000 * x, -(k % 1000), 256, 1
            w.write_event(m.wall_utime + 30, T.CHANNEL_TELEMETRY, m.encode())
        w.write_event(1_700_000_000_000_001, "OTHER_ROBOT", b"\x00\x01")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--events", type=int, default=200000)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-mcap-") as tmp:
        log, out = Path(tmp) / "bench.lcmlog", Path(tmp) / "bench.mcap"
        make_log(log, a.events)
        export_mcap(log, out, overwrite=True)  # warm: bindings loaded, codecs compiled
        w0, c0 = time.perf_counter(), time.process_time()
        st = export_mcap(log, out, overwrite=True)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        res = {"events": st.events, "seconds": round(wall, 3), "cpu_seconds": round(cpu, 3),
               "events_per_s": round(st.events / wall), "events_per_cpu_s": round(st.events / cpu),
               "log_bytes": log.stat().st_size, "mcap_bytes": out.stat().st_size,
               "load_1min": round(os.getloadavg()[0], 2)}
    dst = Path(a.out)
    tmp_dst = dst.with_name(f".{dst.name}.tmp")
    tmp_dst.write_text(json.dumps({"mcap": res}, indent=2) + "\n")
    tmp_dst.replace(dst)
    print(f"  bench-mcap: {res['events_per_s']} events/s ({res['events']} events in "
          f"{res['seconds']} s wall, {res['events_per_cpu_s']} per CPU second; load "
          f"{res['load_1min']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
