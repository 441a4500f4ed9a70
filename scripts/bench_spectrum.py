"""Spectrum benchmarks for `make bench`: writes the "spectrum" section of build/bench.json.

    python scripts/bench_spectrum.py OUT.json [--scenarios DIR] [--quick]

Sections (docs/spectrum.md explains them):

- ``continuous_ms`` / ``sampled_ms`` / ``certified``: every shipped scenario, median of 5 calls of
  ``rightmost_roots(closed_loop(sc), count=10)`` and ``sampled_spectrum(sc, quantize(sc),
  count=10)``;
- ``chains``: spring-mass chains with delayed PD feedback (:func:`chain`), n states and m delays,
  in-process milliseconds of ``rightmost_roots(dde, count=10)`` (min and median of 5), the
  certificate, and the peer ``tdcpy.roots`` on the same system and region: its time, the ratio,
  and the largest relative distance from each of our roots to its nearest tdcpy root;
- ``literature``: the same for two published test systems (:func:`literature`);
- ``tdcpy_lambert``: x' = -x(t - 1), where tdcpy drops the all-zero A0 and returns only -1;
- ``sampled_delay``: the sampled loop of szaksz2021-pd-stable with its delay line raised to N
  samples at 10 kHz (each case in its own process: wall time and peak resident memory of that
  process, which includes the interpreter and numpy/scipy, ~70 MB); N = 500 also with the dense
  method and the largest relative difference between the two on every root reported;
- ``sampled_agreement``: dense against structured on every shipped loop and on copies with the
  delays scaled by 0.37 and 2.3 (counts certified, largest relative difference);
- ``sampled_accuracy_40_digits``: both against a 40-digit Newton on det T (mpmath) where they
  differ most;
- ``long_delay_scenario``: the shipped 5000-sample scenario: sampled spectrum and `tauctl verify`.

Every case runs under a time limit and an address-space limit (a dense eigenproblem that would
swap the machine is stopped, not waited for); such a case reports ``"timeout"`` or ``"error"``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHAINS = [(10, 1), (20, 1), (20, 4), (40, 1), (40, 8), (80, 1), (80, 10), (100, 10)]
SAMPLED_N = [500, 5000, 65535]
CASE_TIMEOUT = 180.0  # [s]
CASE_MEMORY = 4 * 1024**3  # [bytes] address space of one case's process


# ----------------------------------------------------------------------------- the generator
def chain(n: int, m: int, k: float = 100.0, c: float = 0.1, kp: float = 50.0, kd: float = 5.0):
    """Spring-mass chain with delayed PD feedback, n = 2 nm states (docs/spectrum.md).

    nm = n/2 unit masses [kg] in a fixed-free chain: mass 0 tied to the ground and each mass to
    the next by a spring k [N/m] and a damper c [N s/m]. m actuators on masses a_j = j nm // m
    (j = 0..m-1), each a collocated PD loop u_j = -kp q_a(t - tau_j) - kd q_a'(t - tau_j) with its
    own delay tau_j = 0.01 (1 + j/2) s: m distinct delays, each of rank one.
    """
    import numpy as np
    from tauctl.dde import DDE, Feedback

    nm = n // 2
    kk = np.diag(np.r_[2 * k * np.ones(nm - 1), k]) - k * (np.eye(nm, k=1) + np.eye(nm, k=-1))
    cc = np.diag(np.r_[2 * c * np.ones(nm - 1), c]) - c * (np.eye(nm, k=1) + np.eye(nm, k=-1))
    b = np.zeros((nm, m))
    fb = []
    for j in range(m):
        a = j * nm // m
        b[a, j] = 1.0
        gq, gv = np.zeros((m, nm)), np.zeros((m, nm))
        gq[j, a], gv[j, a] = -kp, -kd
        fb.append(Feedback(0.01 * (1 + 0.5 * j), gq, gv))
    return DDE.from_mechanical(np.eye(nm), cc, kk, b, fb)


def literature(name: str):
    """Published test systems: Verheyden, Luzyanina, Roose (2008), J. Comput. Appl. Math. 214
    (4 states, one delay; 67 roots right of Re s = -2.5) and Wu, Michiels (2012),
    J. Comput. Appl. Math. 236 (their 3-state, three-delay example)."""
    import numpy as np
    from tauctl.dde import DDE

    if name == "verheyden2008":
        a0 = [[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, -10, -4], [0, 0, 4, -10]]
        a1 = [[3, 3, 3, 3], [0, -1.5, 0, 0], [0, 0, 3, -5], [0, 5, 5, 5]]
        return DDE(np.array(a0, float), [(1.0, np.array(a1, float))]), {"min_re": -2.5}
    a0 = [[-9.6713, -9.7546, -9.4913], [1.8381, 1.7961, 9.5716], [1.3647, -2.7957, -7.3561]]
    a1 = [[1.0115, -9.3006, 5.3222], [7.2688, -1.1960, 9.9968], [3.6508, -1.2035, -4.8507]]
    a2 = [[7.7163, 4.5911, -5.5072], [-9.0056, -0.0260, -7.5404], [-3.3669, 0.9332, -0.2958]]
    a3 = [[7.4808, -7.2571, 9.4377], [2.8285, -7.1768, -1.4221], [-1.0353, 9.6519, 5.1208]]
    terms = [(0.1, a1), (0.15, a2), (0.25, a3)]
    return DDE(np.array(a0), [(t, np.array(a)) for t, a in terms]), {"count": 10}


def _timed(fn, repeats: int, budget_s: float = 30.0) -> tuple[list[float], object]:
    """Up to ``repeats`` calls, stopping once ``budget_s`` seconds are spent (at least one).
    Returns the wall times [s] and the result; the CPU times of the calls are in ``_CPU``."""
    out = None
    times: list[float] = []
    _CPU.clear()
    while len(times) < repeats and (not times or sum(times) + times[-1] <= budget_s):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        times.append(time.perf_counter() - t0)
        _CPU.append(time.process_time() - c0)
    return times, out


# CPU time of the calls timed last: on a shared machine the wall time grows with the load, the
# CPU time of a single-threaded computation much less
_CPU: list[float] = []


# ----------------------------------------------------------------------------- cases
def case_chain(n: int, m: int, name: str | None = None) -> dict:
    import numpy as np
    from tauctl.numerics import single_thread_blas
    from tauctl.spectrum import rightmost_roots

    rightmost_roots(chain(4, 1), count=4)  # warm up (lazy imports)
    dde, kw = literature(name) if name else (chain(n, m), {"count": 10})
    times, sp = _timed(lambda: rightmost_roots(dde, **kw), 5)
    cert = sp.certificate
    out = {
        "n": dde.n,
        "delays": len(dde.delays),
        "call": f"rightmost_roots(dde, {', '.join(f'{k}={v}' for k, v in kw.items())})",
        "ms_min": round(1e3 * min(times), 3),
        "ms_median": round(1e3 * statistics.median(times), 3),
        "cpu_ms_min": round(1e3 * min(_CPU), 3),
        "certified": bool(cert.ok),
        "roots": len(sp.roots),
        "region_count": int(cert.count),
        "N": int(sp.N),
    }
    try:
        import tdcpy
    except ImportError:  # pragma: no cover - the dev dependency is missing
        return out
    mats = [np.asarray(dde.A0)] + [np.asarray(a) for _, a in dde.delays]
    sys_ = tdcpy.RDDE(A=mats, hA=[0.0] + [t for t, _ in dde.delays])
    x0 = cert.region[0]
    try:
        with single_thread_blas():
            ptimes, (peer, _) = _timed(lambda: tdcpy.roots(sys_, r=x0), 3)
            pcpu = min(_CPU)
    except Exception as exc:  # noqa: BLE001 - the peer's failure is a result, reported as such
        out["tdcpy_error"] = f"{type(exc).__name__}: {exc}"[:200]
        return out
    peer = np.asarray(peer, dtype=complex)
    peer = peer[(peer.real >= x0) & (np.abs(peer.imag) <= cert.region[3])]
    diffs = [float(np.min(np.abs(peer - r.value)) / abs(r.value)) for r in sp.roots if peer.size]
    out.update(
        tdcpy_ms_min=round(1e3 * min(ptimes), 3),
        tdcpy_cpu_ms_min=round(1e3 * pcpu, 3),
        tdcpy_over_tauctl=round(min(ptimes) / min(times), 2),
        tdcpy_over_tauctl_cpu=round(pcpu / out["cpu_ms_min"] * 1e3, 2),
        tdcpy_region_count=int(peer.size),
        tdcpy_max_rel_diff=max(diffs) if diffs else None,
    )
    return out


def case_lambert() -> dict:
    import numpy as np
    import tdcpy
    from tauctl.dde import DDE
    from tauctl.spectrum import rightmost_roots

    sp = rightmost_roots(DDE([[0.0]], [(1.0, [[-1.0]])]), min_re=-2.5)
    peer, _ = tdcpy.roots(tdcpy.RDDE(A=[np.zeros((1, 1)), -np.ones((1, 1))], hA=[0.0, 1.0]), r=-2.5)
    return {
        "system": "x' = -x(t - 1), Re s >= -2.5",
        "tauctl": [[r.re, r.im] for r in sp.roots],
        "tdcpy": [[float(np.real(z)), float(np.imag(z))] for z in np.atleast_1d(peer)],
        "tdcpy_correct": bool(len(np.atleast_1d(peer)) == len(sp.roots)),
        "note": "tdcpy drops the all-zero A0 and takes its delay-free branch",
    }


def _delayed_pd(samples: int):
    from tauctl.scenario import load, with_controller_params

    sc = load(ROOT / "scenarios" / "szaksz2021-pd-stable.toml")
    return with_controller_params(sc, {"tau": samples / sc.loop.rate})


def case_sampled(samples: int, method: str) -> dict:
    import numpy as np
    from tauctl.quantize import quantize
    from tauctl.sampled import sampled_spectrum

    sc = _delayed_pd(samples)
    t0, c0 = time.perf_counter(), time.process_time()
    cfg = quantize(sc)
    kw = {} if method == "default" else {"method": method}
    sp = sampled_spectrum(sc, cfg, count=10, **kw)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {
        "samples": samples,
        "method": getattr(sp, "method", "dense"),
        "s": round(wall, 3),
        "cpu_s": round(cpu, 3),
        "peak_MB": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "certified": bool(getattr(sp, "certificate", {}).get("ok", True)),
        "roots": [[r.re, r.im] for r in sp.roots],
        "rightmost": [float(np.real(sp.roots[0].value)), float(np.imag(sp.roots[0].value))],
    }


def case_long_scenario() -> dict:
    from tauctl.quantize import quantize
    from tauctl.sampled import sampled_spectrum
    from tauctl.scenario import load

    sc = load(ROOT / "scenarios" / "ochoa2019-pr-sigma-star-long-delay.toml")
    t0, c0 = time.perf_counter(), time.process_time()
    sp = sampled_spectrum(sc, quantize(sc), count=10)
    t1, c1 = time.perf_counter(), time.process_time()
    res = subprocess.run(
        [sys.executable, "-m", "tauctl", "verify", str(sc.path), "--json"],
        capture_output=True,
        text=True,
        timeout=CASE_TIMEOUT,
    )
    t2 = time.perf_counter()
    return {
        "scenario": sc.name,
        "sampled_spectrum_s": round(t1 - t0, 3),
        "sampled_spectrum_cpu_s": round(c1 - c0, 3),
        "certified": bool(sp.certificate.get("ok", False)),
        "verify_s": round(t2 - t1, 2),
        "verify_exit": res.returncode,
    }


def case_agreement() -> dict:
    """Dense against structured on every shipped loop and on copies with the controller delays
    scaled by 0.37 and 2.3, right of Re s = -60 and -250 (the dense one only where its size
    allows a comparison in reasonable time)."""
    import numpy as np
    from tauctl.quantize import quantize
    from tauctl.sampled import firmware_loop, loop_spectrum
    from tauctl.scenario import load, with_controller_params

    fields = {"pd": ("tau",), "pr": ("tau",), "fblin_pr": ("tau",), "pid_tdf": ("T",)}
    fields["receptance"] = ("tau_f", "tau_g")
    cases = certified = 0
    worst, where = 0.0, ""
    for path in sorted((ROOT / "scenarios").glob("*.toml")):
        sc0 = load(path)
        if sc0.kind != "closed_loop":
            continue
        for fac in (0.37, 1.0, 2.3):
            keys = fields.get(sc0.controller.kind, ())
            if not keys and fac != 1.0:
                continue
            sc = with_controller_params(sc0, {k: sc0.controller[k] * fac for k in keys})
            loop = firmware_loop(sc, quantize(sc))
            if loop.size > 700:
                continue
            for line in (-60.0, -250.0):
                a = loop_spectrum(loop, method="dense", min_re=line)
                b = loop_spectrum(loop, method="structured", min_re=line)
                cases += 1
                got = np.array([r.value for r in b.roots])
                ok = b.certificate["ok"] and got.size == len(a.roots)
                certified += int(ok)
                for r in a.roots:
                    d = float(np.min(np.abs(got - r.value)) / abs(r.value)) if got.size else 1.0
                    if d > worst:
                        worst, where = d, f"{sc.name} x{fac} Re s >= {line:g}: {r.value:.6g}"
    return {
        "cases": cases,
        "certified_and_same_count": certified,
        "max_rel_diff": worst,
        "max_at": where,
    }


def case_accuracy() -> dict:
    """Both methods against a 40-digit Newton on det T (mpmath) from the structured roots, on the
    loops where they differ most: the largest relative error of each."""
    import mpmath as mp
    import numpy as np
    from tauctl.quantize import quantize
    from tauctl.sampled import firmware_loop, loop_spectrum
    from tauctl.scenario import load, with_controller_params
    from tauctl.zroots import reduce

    mp.mp.dps = 40
    out = {}
    cases = [
        ("ochoa2019-pr-sigma-star", {}, -300.0),
        ("szaksz2021-pd-stable", {}, -300.0),
        ("araujo2021-tc2-k", {"tau_f": 0.04 * 2.3, "tau_g": 0.05 * 2.3}, -250.0),
    ]
    for name, params, line in cases:
        sc = load(ROOT / "scenarios" / f"{name}.toml")
        if params:
            sc = with_controller_params(sc, params)
        loop = firmware_loop(sc, quantize(sc))
        a = loop_spectrum(loop, method="dense", min_re=line)
        b = loop_spectrum(loop, method="structured", min_re=line)
        red = reduce(loop.P)
        ts = mp.mpf(loop.Ts)
        terms = [(d, mp.matrix(c.tolist())) for d, c in red.terms]

        def det(s, terms=terms, n=red.n, ts=ts):
            z = mp.exp(s * ts)
            t = mp.eye(n) * z
            for d, c in terms:
                t -= c * z ** (-d)
            return mp.det(t)

        ea = eb = 0.0
        dense = np.array([r.value for r in a.roots])
        for r in b.roots:
            if r.im < 0:
                continue
            s = mp.mpc(r.value)
            for _ in range(40):
                h = mp.mpf("1e-15") * max(1, abs(s))
                step = det(s) / ((det(s + h) - det(s - h)) / (2 * h))
                s -= step
                if abs(step) < mp.mpf(10) ** -30 * abs(s):
                    break
            ref = complex(s)
            eb = max(eb, abs(r.value - ref) / abs(ref))
            ea = max(ea, float(np.min(np.abs(dense - ref))) / abs(ref))
        out[f"{sc.name}{'-delays-x2.3' if params else ''}"] = {
            "roots": len(b.roots),
            "dense_max_rel_err": ea,
            "structured_max_rel_err": eb,
        }
    return out


CASES = {
    "chain": lambda a: case_chain(int(a.get("n", 0)), int(a.get("m", 0)), a.get("name")),
    "lambert": lambda a: case_lambert(),
    "sampled": lambda a: case_sampled(int(a["samples"]), a.get("method", "default")),
    "long": lambda a: case_long_scenario(),
    "agreement": lambda a: case_agreement(),
    "accuracy": lambda a: case_accuracy(),
}


def run_case(args: dict, timeout: float = CASE_TIMEOUT) -> dict:
    """One case in its own process, under ``timeout`` and CASE_MEMORY."""
    cmd = [sys.executable, __file__, "--case", json.dumps(args)]
    t0 = time.perf_counter()
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {**args, "result": "timeout", "after_s": timeout}
    if res.returncode != 0:
        last = (res.stderr.strip().splitlines() or ["?"])[-1]
        return {**args, "result": "error", "error": last[:200]}
    out = json.loads(res.stdout.strip().splitlines()[-1])
    out["process_s"] = round(time.perf_counter() - t0, 2)
    return out


def scenario_bench(scenario_dir: Path, repeats: int = 5) -> dict:
    """The per-scenario figures (in-process, median of ``repeats``)."""
    from tauctl.models import closed_loop
    from tauctl.quantize import quantize
    from tauctl.sampled import sampled_spectrum
    from tauctl.scenario import load
    from tauctl.spectrum import rightmost_roots

    cont: dict[str, float] = {}
    samp: dict[str, float] = {}
    cont_cpu: dict[str, float] = {}
    samp_cpu: dict[str, float] = {}
    certified: dict[str, bool] = {}
    for path in sorted(scenario_dir.glob("*.toml")):
        sc = load(path)
        dde = closed_loop(sc)
        times, spec = _timed(lambda dde=dde: rightmost_roots(dde, count=10), repeats)
        cont[sc.name] = round(1e3 * statistics.median(times), 3)
        cont_cpu[sc.name] = round(1e3 * min(_CPU), 3)
        certified[sc.name] = bool(spec.certificate.ok)
        if sc.kind == "dde":
            continue
        cfg = quantize(sc)
        times, _ = _timed(lambda sc=sc, cfg=cfg: sampled_spectrum(sc, cfg, count=10), repeats)
        samp[sc.name] = round(1e3 * statistics.median(times), 3)
        samp_cpu[sc.name] = round(1e3 * min(_CPU), 3)
    key = "araujo2021-tc1-k"
    return {
        "continuous_ms": cont,
        "sampled_ms": samp,
        "continuous_cpu_ms_min": cont_cpu,
        "sampled_cpu_ms_min": samp_cpu,
        "certified": certified,
        "four_state_two_delay_ms": cont.get(key),
        "four_state_two_delay_case": key,
        "repeats": repeats,
        "call": "rightmost_roots(closed_loop(sc), count=10); sampled_spectrum(sc, quantize(sc), "
        "count=10)",
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?")
    ap.add_argument("--scenarios", default=str(ROOT / "scenarios"))
    ap.add_argument("--case", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--quick", action="store_true", help="skip the 65 535-sample case")
    args = ap.parse_args(argv)
    if args.case is not None:
        resource.setrlimit(resource.RLIMIT_AS, (CASE_MEMORY, CASE_MEMORY))
        spec = json.loads(args.case)
        import scipy.linalg  # noqa: F401 - loads both OpenBLAS, which single_thread_blas limits
        from tauctl.numerics import single_thread_blas

        with single_thread_blas():
            print(json.dumps(CASES[spec["kind"]](spec)))
        return 0
    if not args.out:
        ap.error("OUT.json is required")
    load0 = os.getloadavg()
    import scipy.linalg  # noqa: F401 - loads both OpenBLAS, which single_thread_blas limits
    from tauctl.numerics import single_thread_blas

    with single_thread_blas():  # no idle BLAS threads spinning into the CPU times either
        out = scenario_bench(Path(args.scenarios))
    out["chains"] = {f"n{n}_d{m}": run_case({"kind": "chain", "n": n, "m": m}) for n, m in CHAINS}
    out["literature"] = {
        name: run_case({"kind": "chain", "name": name})
        for name in ("verheyden2008", "wu_michiels2012")
    }
    out["tdcpy_lambert"] = run_case({"kind": "lambert"})
    sampled = {}
    for n in SAMPLED_N if not args.quick else SAMPLED_N[:-1]:
        sampled[f"N{n}"] = run_case({"kind": "sampled", "samples": n})
    dense = run_case({"kind": "sampled", "samples": 500, "method": "dense"})
    sampled["N500_dense"] = dense
    if "roots" in dense and "roots" in sampled.get("N500", {}):
        a = [complex(*r) for r in dense["roots"]]
        b = [complex(*r) for r in sampled["N500"]["roots"]]
        sampled["N500_max_rel_diff_vs_dense"] = (
            max(min(abs(x - y) for y in b) / abs(x) for x in a) if len(a) == len(b) else None
        )
    out["sampled_delay"] = sampled
    out["sampled_agreement"] = run_case({"kind": "agreement"}, timeout=4 * CASE_TIMEOUT)
    out["sampled_accuracy_40_digits"] = run_case({"kind": "accuracy"})
    out["long_delay_scenario"] = run_case({"kind": "long"})
    # a shared machine: the load when the run started and ended, to read the times against
    out["load_average_1min"] = [round(load0[0], 2), round(os.getloadavg()[0], 2)]
    out["cpus"] = os.cpu_count()
    Path(args.out).write_text(json.dumps({"spectrum": out}, indent=2, sort_keys=True) + "\n")
    print(json.dumps({k: out[k] for k in ("chains", "sampled_delay")}, indent=1), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT / "host"))
    if os.environ.get("TAUCTL_BENCH_PYTHONPATH"):  # measure another checkout's package
        sys.path.insert(0, os.environ["TAUCTL_BENCH_PYTHONPATH"])
    sys.exit(main())
