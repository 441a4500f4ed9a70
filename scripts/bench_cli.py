"""CLI benchmark (make bench-cli): start-up time and the simulator's peak memory, whole processes.

1. Start-up. Wall time of whole ``tauctl`` processes, min of REPEATS (the machine is shared, so
   the minimum is the figure that says what the code costs): ``tauctl --help`` (the parser of
   every command: no numpy, scipy, matplotlib, lcm or native library), and a small
   ``tauctl spectrum scenarios/dde-lambert.toml --count 4`` (the whole command: numpy, scipy,
   the scenario, the continuous engine, the output). Targets 0.3 s and 0.35 s. The CPU time
   (user + system, min of the same runs) and the load average are reported beside: on a
   loaded machine the wall time measures the neighbours, the CPU time the code.

2. Memory. Peak resident set (``ru_maxrss`` of the child from ``wait4``) and wall time of
   ``tauctl sim scenarios/szaksz2021-pd-stable.toml --duration 2000`` at 10 kHz (20 million
   periods), with ``--out run.csv`` (streamed; the CSV, about 3.6 GB, is written in a
   temporary folder under build/ and removed) and without (bounded trace). Target 150 MB each.
   ``--quick`` runs 200 s instead (for a smoke run; the JSON says which).

Writes JSON {"cli": {...}} to --out.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TAUCTL = [sys.executable, "-m", "tauctl"]
REPEATS = 5
SIM_SCENARIO = "scenarios/szaksz2021-pd-stable.toml"
SPECTRUM = ["spectrum", "scenarios/dde-lambert.toml", "--count", "4"]
TARGETS = {"help_s": 0.3, "spectrum_s": 0.35, "sim_out_peak_mb": 150, "sim_peak_mb": 150}


def _console_script() -> list[str]:
    """The installed ``tauctl`` entry point (what a user runs), else ``python -m tauctl``."""
    exe = Path(sys.executable).with_name("tauctl")
    return [str(exe)] if exe.exists() else TAUCTL


def _run(argv: list[str], cwd: Path) -> tuple[float, float, float]:
    """Wall time [s], peak RSS [MB] and CPU time (user + system) [s] of one process."""
    t0 = time.perf_counter()
    p = subprocess.Popen(argv, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, ru = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    p.returncode = os.waitstatus_to_exitcode(status)
    err = p.stderr.read().decode(errors="replace") if p.stderr else ""
    if p.returncode != 0:
        raise SystemExit(f"bench-cli: {' '.join(argv)} exited {p.returncode}: {err[-2000:]}")
    return wall, ru.ru_maxrss / 1024.0, ru.ru_utime + ru.ru_stime


def startup(exe: list[str]) -> dict:
    out = {}
    for key, args in (("help_s", ["--help"]), ("spectrum_s", SPECTRUM)):
        runs = [_run(exe + args, ROOT) for _ in range(REPEATS)]
        walls = [r[0] for r in runs]
        out[key] = round(min(walls), 4)
        out[key.replace("_s", "_all_s")] = [round(w, 4) for w in walls]
        # CPU time of the same processes: what the wall time is on an idle machine
        out[key.replace("_s", "_cpu_s")] = round(min(r[2] for r in runs), 4)
    out["load_average"] = [round(x, 2) for x in os.getloadavg()]
    return out


def memory(exe: list[str], duration: float) -> dict:
    base = ROOT / "build"
    base.mkdir(exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="bench-cli-", dir=base))
    try:
        csv = work / "run.csv"
        w_out, m_out, _ = _run(exe + ["sim", SIM_SCENARIO, "--duration", f"{duration:g}",
                                      "--out", str(csv)], ROOT)
        size = csv.stat().st_size
        w_mem, m_mem, _ = _run(exe + ["sim", SIM_SCENARIO, "--duration", f"{duration:g}"], ROOT)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return {
        "sim_duration_s": duration,
        "sim_periods": int(round(duration * 10000)),
        "sim_out_peak_mb": round(m_out, 1),
        "sim_out_wall_s": round(w_out, 2),
        "sim_out_csv_bytes": size,
        "sim_peak_mb": round(m_mem, 1),
        "sim_wall_s": round(w_mem, 2),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--quick", action="store_true", help="200 s of simulation instead of 2000 s")
    args = ap.parse_args()
    exe = _console_script()
    res = {"tauctl": " ".join(exe), "repeats": REPEATS, "targets": TARGETS}
    res.update(startup(exe))
    res.update(memory(exe, 200.0 if args.quick else 2000.0))
    res["meets_targets"] = {k: res[k] <= v for k, v in TARGETS.items()}
    from tauctl.output import write_text

    write_text(args.out, json.dumps({"cli": res}, indent=2, sort_keys=True) + "\n", "--out")
    print(json.dumps(res, indent=2, sort_keys=True), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
