"""The whole control interrupt per controller kind: instructions (exact) and estimated cycles.

    bench_tick.py --elf TICK_ELF --target-elf TAUCTL_ELF --target-hal BOARD_HAL_O
                  --tick-hal TICK_BOARD_HAL_O --plugin P --runner R --work DIR --out J

runs tauctl-tick.elf (tools/bitexact/tick: the STM32G474 board HAL with its buses in RAM, the
firmware library, the loop) under qemu with the instruction counter's trace, and writes
J = {"loop": {kind: {...}}}: per kind, the interrupt (TIM6_DAC_IRQHandler -> tau_loop_tick: the
HAL's sensor sample of the time base and both encoders, velocity estimates, controller, limits,
watchdog, telemetry snapshot, PWM write) in steady state, the tick that applies a gain swap, the thread's
telemetry read and the thread's side of the swap (tau_loop_cfg_begin + tau_loop_cfg_commit).
Instructions are the plugin's exact counts (the trace lines; the mark counts must agree);
cycles are m4_cycles.py's estimate over the same trace, with the percentage of the control
period at 170 MHz for 10 kHz and 20 kHz loops.

Before measuring, the board HAL compiled for the bench (registers in RAM) is compared with the
target's object: the functions on the interrupt path must be the same instruction sequences
(mnemonics and registers; only address constants differ), so the counts are the target's.
"""

from __future__ import annotations

import argparse
import bisect
import json
import re
import subprocess
import sys
from pathlib import Path

# the vector format, generators and the controller bench's configs (one way: neither imports this)
import bench_fw
import bxvec
import m4_cycles
import numpy as np

__all__ = ["KINDS", "main"]

QEMU = "qemu-system-arm"
NM = "arm-none-eabi-nm"
OBJDUMP = "arm-none-eabi-objdump"
F_CPU = 170e6
N_STEPS, WARM, SWAP_AT = 300, 20, 150
EV_ENABLE, EV_SWAP, EV_FEED, EV_SETPOINT = 1, 16, 32, 64
#: tick targets [instructions per interrupt]
TARGETS = {"pid_tdf": 300, "pd": 200}
#: board_hal.c functions the interrupt runs (TIM6 handler, encoder, actuator, time, gates)
HAL_PATH = ("TIM6_DAC_IRQHandler", "tau_hal_sense", "tau_hal_encoder_read",
            "tau_hal_actuator_write", "tau_hal_time_us", "tau_hal_actuator_enable",
            "tau_hal_fault_set")
LIB_CALLS = ("memset", "memcpy", "memmove", "__aeabi_memset", "__aeabi_memcpy")


def _bench(name: str) -> bench_fw.Bench:
    return next(b for b in bench_fw.BENCHES if b.name == name)


def _kind_params() -> dict[str, list[int]]:
    """Loop configs: the controller bench's gains (realistic, inside their limits) at the
    delays of the papers' cases (PR: Ochoa-Ortega et al. 2019, tau = 34.9 ms = 35 periods)."""
    cap = 64
    pd = bench_fw.bench_params(_bench("tau_pd_clamp"), 3, cap)[:7]
    pid = bench_fw.bench_params(_bench("tau_pid_tdf"), 5, cap)[:14]
    pid_nf = bench_fw.bench_params(_bench("tau_pid_tdf_nofilter"), 5, cap)[:14]
    rec = bench_fw.bench_params(_bench("tau_receptance"), 3, cap)[:37]
    eq42 = bench_fw.bench_params(_bench("tau_pr"), 35, cap)[:36]  # Eq. (42) in the fblin scales
    common = dict(cap=cap, wdg=100, num=7, den=8)
    lp = bxvec.loop_params
    return {
        "none": lp(0, **common),
        "pd": lp(1, pd=pd, **common),
        "pr": lp(2, **common),
        "pid_tdf": lp(3, pid=pid, **common),
        "pid_tdf_nofilter": lp(3, pid=pid_nf, **common),
        "fblin_pr": lp(4, pr=eq42, **common),
        "fblin_fs": lp(5, **common),
        "receptance": lp(6, rec=rec, **common),
    }


KINDS = ("none", "pd", "pr", "pid_tdf", "pid_tdf_nofilter", "fblin_pr", "fblin_fs",
         "receptance")


def _inputs(n: int) -> np.ndarray:
    """Encoder counts of a slow swing (4096 counts a turn: +-0.06 rad, +-0.05 rad), a zero
    setpoint, the feed of a CAN command every 10 periods, one gain swap."""
    t = np.arange(n) * 1e-3
    c0 = np.round(40 * np.sin(2 * np.pi * 2.0 * t)).astype(np.int32)
    c1 = np.round(32 * np.sin(2 * np.pi * 2.0 * t - 0.4)).astype(np.int32)
    ev = np.zeros(n, np.int32)
    ev[::10] |= EV_FEED
    ev[0] |= EV_ENABLE | EV_SETPOINT
    ev[SWAP_AT] |= EV_SWAP
    zeros = np.zeros(n, np.int32)
    t_us = (np.arange(n) * 1000 + 5).astype(np.int32)
    return np.stack([c0, c1, ev, zeros, zeros, zeros, zeros, zeros, zeros, t_us], axis=1)


def _syms(elf: Path) -> dict[str, int]:
    out = subprocess.run([NM, str(elf)], check=True, capture_output=True, text=True).stdout
    return {p[2]: int(p[0], 16) & ~1 for p in (ln.split() for ln in out.splitlines())
            if len(p) == 3}


def _functions(elf: Path) -> tuple[list[int], list[tuple[int, int, str]]]:
    out = subprocess.run([NM, "-S", "--defined-only", str(elf)], check=True, capture_output=True,
                         text=True).stdout
    fns = []
    for p in (ln.split() for ln in out.splitlines()):
        if len(p) == 4 and p[2] in "tTW":
            a = int(p[0], 16) & ~1
            fns.append((a, a + int(p[1], 16), p[3]))
    fns.sort()
    return [f[0] for f in fns], fns


def _insn_seq(obj: Path, fn: str) -> list[str]:
    """Instructions of fn in obj with address constants and branch targets dropped."""
    out = subprocess.run([OBJDUMP, "-d", "--no-show-raw-insn", f"--disassemble={fn}", str(obj)],
                         check=True, capture_output=True, text=True).stdout
    seq = []
    for line in out.splitlines():
        p = line.split("\t")
        if len(p) >= 2 and re.match(r"^\s*[0-9a-f]+:$", p[0]):
            mn = p[1].strip()
            ops = p[2].split(";")[0] if len(p) > 2 else ""
            if mn == ".word":
                ops = "<const>"
            ops = re.sub(r"[0-9a-f]+ <[^>]+>", "<target>", ops)
            # an address constant as an immediate (mov.w rN, #0x40000000): same encoding form
            ops = re.sub(r"#(-?\d+)", lambda m: "#<addr>" if abs(int(m.group(1))) >= 1 << 24
                         else m.group(0), ops)
            seq.append(f"{mn} {ops.strip()}")
    return seq


def check_hal(target: Path, tick: Path) -> None:
    for fn in HAL_PATH:
        a, b = _insn_seq(target, fn), _insn_seq(tick, fn)
        if not a or a != b:
            raise SystemExit(f"bench-tick: {fn}: the bench's board HAL is not the target's code "
                             f"({len(a)} vs {len(b)} instructions)")


def run(elf: Path, plugin: Path, inp: Path, work: Path) -> tuple[str, Path, list[int]]:
    s = _syms(elf)
    lo, hi = s["__counted_start"], s["__counted_end"]
    lo2, hi2 = s["__ramfunc_start"], s["__ramfunc_end"]
    trace, marks, out_bin = work / "tick-trace.txt", work / "tick-marks.txt", work / "tick-out.bin"
    cmd = [QEMU, "-M", "mps2-an386", "-cpu", "cortex-m4", "-display", "none", "-monitor", "none",
           "-serial", "none", "-semihosting-config",
           f"enable=on,target=native,arg=tauctl-tick,arg={inp},arg={out_bin}", "-kernel", str(elf),
           "-plugin", f"{plugin},lo={lo:#x},hi={hi:#x},lo2={lo2:#x},hi2={hi2:#x},"
           f"mark={s['bx_mark']:#x},out={marks},trace={trace}"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    log = p.stdout + p.stderr
    if p.returncode != 0:
        raise SystemExit(f"bench-tick: qemu failed ({p.returncode}):\n{log}")
    counts = [int(ln.split()[2]) for ln in marks.read_text().splitlines() if ln.startswith("mark")]
    return log, trace, counts


def _periph_window() -> tuple[int, int]:
    """Data addresses of the moved peripheral buses (tick/g474_ram.h): each base + 1 MiB."""
    text = (Path(__file__).resolve().parent / "tick" / "g474_ram.h").read_text()
    bases = [int(v, 16) for v in re.findall(r"#define G474_\w+_BASE (0x[0-9a-fA-F]+)u", text)]
    return min(bases), max(bases) + 0x100000


def _pct(cycles: float, hz: float) -> float:
    return round(100.0 * cycles / (F_CPU / hz), 2)


def _summary(ests: list) -> dict:
    ins = np.array([e.insns for e in ests])
    cyc = np.array([e.cycles for e in ests])
    return {"insns": round(float(ins.mean()), 2), "insns_min": int(ins.min()),
            "insns_max": int(ins.max()), "cycles": round(float(cyc.mean()), 1),
            "cycles_max": int(cyc.max()),
            "cycles_bounds": [int(min(e.cycles_min for e in ests)),
                              int(max(e.cycles_max for e in ests))]}


def cmd(a) -> int:
    a.work.mkdir(parents=True, exist_ok=True)
    check_hal(a.target_hal, a.tick_hal)
    bxvec.RUNNER = str(a.runner)
    params = _kind_params()
    inp = _inputs(N_STEPS)
    recs = [bxvec.Record("tick", f"tick_{k}", params[k], inp, 5) for k in KINDS]
    f_in = a.work / "tick.bin"
    bxvec.write_records(f_in, recs)
    log, trace, counts = run(a.elf, a.plugin, f_in, a.work)
    for m in re.finditer(r"^record (\S+) kind=tick init=(-?\d+)", log, re.M):
        if int(m.group(2)) != 0:
            raise SystemExit(f"bench-tick: {m.group(1)}: tau_loop_init failed ({m.group(2)})")
    outs = {r.label: r.outputs for r in bxvec.read_outputs(a.work / "tick-out.bin")}
    windows = m4_cycles.read_windows(trace)
    per_rec = 3 * N_STEPS
    if len(windows) != per_rec * len(KINDS) or len(counts) != 2 * len(windows):
        raise SystemExit(f"bench-tick: {len(windows)} windows, {len(counts)} marks; expected "
                         f"{per_rec * len(KINDS)}")
    deltas = np.array(counts[1::2]) - np.array(counts[0::2])
    if any(len(w) != d for w, d in zip(windows, deltas, strict=True)):
        raise SystemExit("bench-tick: the trace and the instruction counts disagree")
    insns = m4_cycles.disassemble(a.elf)
    model = m4_cycles.Model(periph=_periph_window())
    starts, fns = _functions(a.elf)

    def fn_of(addr: int) -> str:
        i = bisect.bisect_right(starts, addr) - 1
        return fns[i][2] if i >= 0 and addr < fns[i][1] else f"?{addr:#x}"

    res = {}
    for r, kind in enumerate(KINDS):
        w = windows[r * per_rec:(r + 1) * per_rec]
        req, isr, tel = w[0::3], w[1::3], w[2::3]
        o = outs[f"tick_{kind}"]
        if o[-1, 2] != 0 or not o[-1, 1] & 0x100:  # no fault, enabled at the end
            raise SystemExit(f"bench-tick: {kind}: the loop did not run fault-free "
                             f"(faults {o[-1, 2]:#x}, status {o[-1, 1]:#x})")
        steady = [i for i in range(WARM, N_STEPS) if i != SWAP_AT]
        est = [m4_cycles.estimate(isr[i], insns, model, interrupt=True) for i in steady]
        if any(e.fp_insns for e in est):
            raise SystemExit(f"bench-tick: {kind}: FP instructions in the interrupt")
        by: dict[str, int] = {}
        for i in steady:
            for addr, _ in isr[i]:
                f = fn_of(addr)
                by[f] = by.get(f, 0) + 1
        by_fn = {k: round(v / len(steady), 2) for k, v in sorted(by.items(), key=lambda x: -x[1])}
        lib = sorted(f for f in by if f in LIB_CALLS)
        cls: dict[str, float] = {}
        for e in est:
            for k, v in e.by_class.items():
                cls[k] = cls.get(k, 0) + v
        tick = _summary(est)
        swap_tick = m4_cycles.estimate(isr[SWAP_AT], insns, model, interrupt=True)
        swap_thr = m4_cycles.estimate(req[SWAP_AT], insns, model)
        tel_est = [m4_cycles.estimate(tel[i], insns, model) for i in steady]
        e = {
            "tick": tick,
            "pct_period_10khz": _pct(tick["cycles"], 10e3),
            "pct_period_20khz": _pct(tick["cycles"], 20e3),
            "pct_period_20khz_max": _pct(tick["cycles_max"], 20e3),
            "tick_cycles_by_class": {k: round(v / len(est), 1) for k, v in sorted(cls.items())},
            "tick_insns_by_function": by_fn,
            "tick_library_calls": lib,
            "tick_periph_accesses": round(sum(x.periph for x in est) / len(est), 2),
            "swap_tick": {"insns": swap_tick.insns, "cycles": swap_tick.cycles},
            "swap_thread": {"insns": swap_thr.insns, "cycles": swap_thr.cycles},
            "telemetry_read": _summary(tel_est),
        }
        if kind in TARGETS:
            e["target_insns"] = TARGETS[kind]
            e["meets_target"] = bool(tick["insns_max"] <= TARGETS[kind] and not lib)
        res[kind] = e

    a.out.parent.mkdir(parents=True, exist_ok=True)
    model_doc = {"f_cpu_hz": F_CPU, "apb_wait_cycles": model.apb_wait, "refill_nominal": 2,
                 "refill_bounds": [1, 3], "exception_entry_exit": [m4_cycles.ENTRY,
                                                                   m4_cycles.EXIT],
                 "fetch": "zero wait (.ramfunc in CCM SRAM)",
                 "source": "tools/bitexact/m4_cycles.py"}
    a.out.write_text(json.dumps({"loop": res, "loop_model": model_doc}, indent=2,
                                sort_keys=True) + "\n")
    print(f"{'interrupt':18s} {'insns':>7s} {'max':>5s} {'cycles':>7s} {'max':>5s} "
          f"{'%10k':>6s} {'%20k':>6s} {'swap':>5s} {'telem':>6s} {'cfg':>5s}  target")
    for k, e in res.items():
        t = e["tick"]
        tgt = ""
        if "target_insns" in e:
            tgt = f"<= {e['target_insns']}: {'ok' if e['meets_target'] else 'MISSED'}"
        print(f"{k:18s} {t['insns']:7.1f} {t['insns_max']:5d} {t['cycles']:7.1f} "
              f"{t['cycles_max']:5d} {e['pct_period_10khz']:6.2f} {e['pct_period_20khz']:6.2f} "
              f"{e['swap_tick']['insns']:5d} {e['telemetry_read']['insns']:6.1f} "
              f"{e['swap_thread']['insns']:5d}  {tgt}")
    for k, e in res.items():
        if not e.get("meets_target", True):
            top = ", ".join(f"{f} {v:g}" for f, v in list(e["tick_insns_by_function"].items())[:8])
            print(f"  {k}: by function: {top}; library calls: {e['tick_library_calls'] or 'none'}")
    print(f"bench-tick: wrote {a.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--elf", type=Path, required=True)
    ap.add_argument("--target-hal", type=Path, required=True, help="the target's board_hal.o")
    ap.add_argument("--tick-hal", type=Path, required=True, help="the bench's board_hal.o")
    ap.add_argument("--plugin", type=Path, required=True)
    ap.add_argument("--runner", type=Path, required=True, help="native bitexact runner")
    ap.add_argument("--work", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    return cmd(ap.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
