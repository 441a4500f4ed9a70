"""Bit-exactness vectors: generate input records, read output records, compare two runs.

The record format is defined in tools/bitexact/bx_format.h. This script is the host side:

    bxvec.py gen --suite test|bench --list-from build/native/bitexact OUT.bin
    bxvec.py compare IN.bin A.bin B.bin        # exit 1 on any difference
    bxvec.py dump OUT.bin

Each suite is a list of records; a record names a case kind of the C table, its params and
its per-step inputs. `--list-from` asks the runner for its case table (`bitexact --list`), so
records are generated only for the cases compiled in, with the shapes the C code declares.
Inputs are drawn from a fixed seed so that a failure reproduces.
"""

from __future__ import annotations

import argparse
import struct
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["Record", "OutRecord", "write_records", "read_inputs", "read_outputs", "suite"]

IN_MAGIC = 0x31494254
OUT_MAGIC = 0x314F4254
NAME_LEN = 32
I32_MIN, I32_MAX = -(2**31), 2**31 - 1


@dataclass
class Record:
    kind: str
    label: str
    params: list[int]
    inputs: np.ndarray  # (n_steps, n_in) int32
    n_out: int
    mark_from: int = 0xFFFFFFFF  # no marks unless a bench record asks for them
    meta: dict = field(default_factory=dict)


@dataclass
class OutRecord:
    label: str
    init_err: int
    outputs: np.ndarray  # (n_steps, n_out) int32


def _name(s: str) -> bytes:
    b = s.encode()
    if len(b) >= NAME_LEN:
        raise ValueError(f"name too long: {s!r}")
    return b.ljust(NAME_LEN, b"\0")


def write_records(path: Path, records: list[Record]) -> None:
    with open(path, "wb") as f:
        for r in records:
            inp = np.ascontiguousarray(r.inputs, dtype="<i4")
            n_steps, n_in = inp.shape
            f.write(struct.pack("<I", IN_MAGIC))
            f.write(_name(r.kind) + _name(r.label))
            f.write(struct.pack("<5I", len(r.params), n_in, r.n_out, n_steps, r.mark_from))
            f.write(np.asarray(r.params, dtype="<i4").tobytes())
            f.write(inp.tobytes())


def read_inputs(path: Path) -> list[tuple[str, str, int, int]]:
    """(kind, label, n_steps, n_out) of each input record."""
    data = Path(path).read_bytes()
    pos, res = 0, []
    while pos < len(data):
        (magic,) = struct.unpack_from("<I", data, pos)
        if magic != IN_MAGIC:
            raise ValueError(f"{path}: bad input magic at {pos}")
        kind = data[pos + 4 : pos + 36].rstrip(b"\0").decode()
        label = data[pos + 36 : pos + 68].rstrip(b"\0").decode()
        n_params, n_in, n_out, n_steps, _ = struct.unpack_from("<5I", data, pos + 68)
        pos += 88 + 4 * (n_params + n_in * n_steps)
        res.append((kind, label, n_steps, n_out))
    return res


def read_outputs(path: Path) -> list[OutRecord]:
    data = Path(path).read_bytes()
    pos, res = 0, []
    while pos < len(data):
        if len(data) - pos < 48:
            raise ValueError(f"{path}: truncated output record at {pos}")
        (magic,) = struct.unpack_from("<I", data, pos)
        if magic != OUT_MAGIC:
            raise ValueError(f"{path}: bad output magic at {pos}")
        label = data[pos + 4 : pos + 36].rstrip(b"\0").decode()
        init_err, n_out, n_steps = struct.unpack_from("<iII", data, pos + 36)
        pos += 48
        nbytes = 4 * n_out * n_steps
        if len(data) - pos < nbytes:
            raise ValueError(f"{path}: truncated outputs of {label}")
        out = np.frombuffer(data, dtype="<i4", count=n_out * n_steps, offset=pos)
        res.append(OutRecord(label, init_err, out.reshape(n_steps, n_out)))
        pos += nbytes
    return res


# ---------------------------------------------------------------------------- input generators
def _edges() -> np.ndarray:
    e = [0, 1, -1, 2, -2, I32_MAX, I32_MIN, I32_MAX - 1, I32_MIN + 1, 1 << 30, -(1 << 30)]
    e += [(1 << k) - 1 for k in range(1, 31)] + [-(1 << k) for k in range(1, 31)]
    e += [(1 << k) + 1 for k in range(1, 30)]
    return np.array(e, dtype=np.int64)


def mixed_i32(rng: np.random.Generator, n: int) -> np.ndarray:
    """int32 samples: a third uniform over the full range, a third edge values (±full scale,
    powers of two ± 1, 0, ±1), a third small magnitudes (rounding ties live there)."""
    a = rng.integers(I32_MIN, I32_MAX, n, endpoint=True, dtype=np.int64)
    pick = rng.integers(0, 3, n)
    edges = _edges()
    a = np.where(pick == 1, edges[rng.integers(0, len(edges), n)], a)
    small = rng.integers(-(1 << 12), 1 << 12, n, endpoint=True) << rng.integers(0, 20, n)
    a = np.where(pick == 2, small, a)
    return a.astype(np.int32)


def signal_q31(rng: np.random.Generator, n: int, amp: float = 0.9, periods: float = 3.0,
               noise: float = 0.02) -> np.ndarray:
    """A slowly varying Q31 signal (sines plus noise) that visits most of the range, so a
    controller's output crosses its limits and its delay line wraps."""
    t = np.arange(n) / max(n, 1)
    x = amp * np.sin(2 * np.pi * periods * t + rng.uniform(0, 2 * np.pi))
    x += 0.3 * amp * np.sin(2 * np.pi * 7.3 * periods * t)
    x += noise * rng.standard_normal(n)
    return np.clip(np.round(x * 2**31), I32_MIN, I32_MAX).astype(np.int32)


def q31(v: float) -> int:
    return int(np.clip(round(v * 2**31), I32_MIN, I32_MAX))


def gain(v: float, s_min: int = 5) -> tuple[int, int]:
    """(mantissa, shift) of a scaled gain, normalised like tau_gain_from_double."""
    if v == 0:
        return 0, s_min
    s = 62
    while s > s_min and abs(v) * 2.0**s >= 2**31 - 0.5:
        s -= 1
    m = int(round(v * 2.0**s))
    if abs(m) > I32_MAX:
        raise ValueError(f"gain {v} does not fit with shift >= {s_min}")
    return m, s


# ---------------------------------------------------------------------------- suites
def _fixed(rng, n_in, n_out) -> list[Record]:
    n = 20000
    cols = [mixed_i32(rng, n), mixed_i32(rng, n), mixed_i32(rng, n),
            rng.integers(0, 70, n).astype(np.int32), rng.integers(0, 80, n).astype(np.int32)]
    return [Record("fixed", "fixed_ops", [], np.stack(cols, axis=1), n_out)]


def _delay(rng, n_in, n_out) -> list[Record]:
    recs = []
    for cap, dly in [(1, 0), (2, 1), (8, 0), (8, 7), (64, 33), (4096, 4095), (8192, 1)]:
        n = max(3 * cap, 300)
        x = mixed_i32(rng, n)
        k = rng.integers(0, 2 * cap, n).astype(np.int32)
        frac = mixed_i32(rng, n)
        fill = int(mixed_i32(rng, 1)[0])
        recs.append(Record("delay", f"delay_c{cap}_n{dly}", [cap, dly, fill],
                           np.stack([x, k, frac], axis=1), n_out))
    # Rejected configs: the init error is compared, no steps run.
    for cap, dly in [(8, 8), (6, 1), (0, 0)]:
        recs.append(Record("delay", f"delay_bad_c{cap}_n{dly}", [cap, dly, 0],
                           np.zeros((4, 3), np.int32), n_out))
    return recs


def _ref_pid(rng, n_in, n_out) -> list[Record]:
    n = 3000
    recs = []
    kp, ki, kd = q31(0.4), q31(0.01), q31(0.2)
    for var in (0, 1):
        e = signal_q31(rng, n, amp=0.5)
        recs.append(Record("ref_pid", f"ref_pid_v{var}", [var, kp, ki, kd, q31(0.5), q31(0.6)],
                           e.reshape(-1, 1), n_out))
    return recs


GENERATORS = {"fixed": _fixed, "delay": _delay, "ref_pid": _ref_pid}


def list_cases(runner: str) -> dict[str, tuple[int, int, int]]:
    out = subprocess.run([runner, "--list"], check=True, capture_output=True, text=True).stdout
    cases = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 5 and parts[0] == "case":
            cases[parts[1]] = (int(parts[2]), int(parts[3]), int(parts[4]))
    return cases


def suite(name: str, cases: dict[str, tuple[int, int, int]], seed: int = 20240607) -> list[Record]:
    rng = np.random.default_rng(seed)
    recs: list[Record] = []
    for kind, (n_params, n_in, n_out) in cases.items():
        gen = GENERATORS.get(kind)
        if gen is None:
            raise SystemExit(f"bxvec: no generator for case '{kind}'")
        for r in gen(rng, n_in, n_out):
            if r.inputs.shape[1] != n_in or len(r.params) != n_params:
                raise SystemExit(f"bxvec: generator for '{kind}' disagrees with the C case shape")
            recs.append(r)
    return recs


# ---------------------------------------------------------------------------- compare
def compare(inp: Path, a_path: Path, b_path: Path) -> int:
    expected = read_inputs(inp)
    a, b = read_outputs(a_path), read_outputs(b_path)
    bad = 0
    if len(a) != len(expected) or len(b) != len(expected):
        print(f"bitexact: record count differs: inputs {len(expected)}, {a_path.name} {len(a)}, "
              f"{b_path.name} {len(b)}")
        return 1
    words = 0
    for (kind, label, n_steps, n_out), ra, rb in zip(expected, a, b):
        problems = []
        if ra.label != label or rb.label != label:
            problems.append(f"labels {ra.label!r}/{rb.label!r}")
        if ra.init_err != rb.init_err:
            problems.append(f"init_err {ra.init_err} vs {rb.init_err}")
        elif ra.init_err == 0 and (ra.outputs.shape != (n_steps, n_out)):
            problems.append(f"shape {ra.outputs.shape}, expected {(n_steps, n_out)}")
        if ra.outputs.shape != rb.outputs.shape:
            problems.append(f"shapes {ra.outputs.shape} vs {rb.outputs.shape}")
        else:
            diff = np.argwhere(ra.outputs != rb.outputs)
            if len(diff):
                s, j = diff[0]
                problems.append(f"{len(diff)} words differ; first at step {s} output {j}: "
                                f"{ra.outputs[s, j]} vs {rb.outputs[s, j]}")
            words += ra.outputs.size
        if problems:
            bad += 1
            print(f"  DIFF {label} ({kind}): " + "; ".join(problems))
    print(f"bitexact: {len(expected)} records, {words} output words compared, "
          f"{bad} records differ ({a_path.name} vs {b_path.name})")
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("gen")
    g.add_argument("--suite", default="test")
    g.add_argument("--list-from", required=True, help="native runner binary (for --list)")
    g.add_argument("--seed", type=int, default=20240607)
    g.add_argument("out", type=Path)
    c = sub.add_parser("compare")
    c.add_argument("inp", type=Path)
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    d = sub.add_parser("dump")
    d.add_argument("out", type=Path)
    args = ap.parse_args(argv)
    if args.cmd == "gen":
        recs = suite(args.suite, list_cases(args.list_from), args.seed)
        write_records(args.out, recs)
        steps = sum(r.inputs.shape[0] for r in recs)
        print(f"bxvec: {len(recs)} records, {steps} steps -> {args.out}")
        return 0
    if args.cmd == "compare":
        return compare(args.inp, args.a, args.b)
    for r in read_outputs(args.out):
        print(f"{r.label}: init_err={r.init_err} outputs={r.outputs.shape}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
