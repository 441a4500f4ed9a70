"""Run a libFuzzer target for a fixed time from a copy of its saved corpus and write its rate.

Writes ``{"fuzz": {NAME: {"exec_per_s": ..., "executions": ..., "seconds": ...}}}`` (a fragment
that scripts/merge_bench.py merges into build/bench.json); exits 1 if the target crashed.
"""

import argparse
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--target", required=True)
    ap.add_argument("--corpus", required=True)
    ap.add_argument("--seconds", type=int, default=20)
    ap.add_argument("--name", required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-fuzz-") as tmp:
        work = Path(tmp) / "corpus"
        shutil.copytree(a.corpus, work)
        proc = subprocess.run(
            [*shlex.split(a.target), f"-max_total_time={a.seconds}", "-print_final_stats=1",
             f"-artifact_prefix={tmp}/", str(work)],
            capture_output=True, text=True)
    stats = dict(re.findall(r"^stat::(\w+):\s+(\d+)", proc.stderr, re.M))
    if proc.returncode != 0 or "number_of_executed_units" not in stats:
        sys.stderr.write(proc.stderr[-3000:])
        return 1
    n = int(stats["number_of_executed_units"])
    res = {"exec_per_s": int(stats["average_exec_per_sec"]), "executions": n,
           "seconds": a.seconds, "peak_rss_mb": int(stats.get("peak_rss_mb", 0)),
           "load_1min": round(os.getloadavg()[0], 2)}
    out = Path(a.out)
    tmp_out = out.with_name(f".{out.name}.tmp")
    tmp_out.write_text(json.dumps({"fuzz": {a.name: res}}, indent=2) + "\n")
    tmp_out.replace(out)
    print(f"  bench-fuzz [{a.name}]: {res['exec_per_s']} exec/s ({n} executions in "
          f"{a.seconds} s, load {res['load_1min']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
