"""``tauctl hopf``: Hopf point and limit-cycle amplitude of the saturated delayed PD."""

from __future__ import annotations

import argparse
import json
import math

from ..errors import ModelError
from . import _args as A

__all__ = ["add_subparser"]


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "hopf",
        help="Hopf bifurcation of the saturated PD on the two-mass arm (Szaksz-Stepan Eqs. 44-49)",
        description=(
            "Critical gain, frequency, Poincare-Lyapunov coefficient and limit-cycle amplitude. "
            "Dimensionless (--alpha --mu --kd --q, gains kp) or physical (--m1 --m2 --stiffness "
            "--tau --Kd --Q, gains Kp in N/m)."
        ),
    )
    g = p.add_argument_group("dimensionless (Eqs. 5-6)")
    g.add_argument("--alpha", type=A.positive, help="tau sqrt(k/m2) (> 0)")
    g.add_argument("--mu", type=A.positive, help="m2/m1 (> 0)")
    g.add_argument("--kd", type=A.finite, help="Kd tau/m1")
    g.add_argument("--q", type=A.positive, help="Q tau^2/m1 (> 0)")
    ph = p.add_argument_group("physical")
    ph.add_argument("--m1", type=A.number(0, lo_open=True, unit="kg"), help="actuated mass [kg]")
    ph.add_argument("--m2", type=A.number(0, lo_open=True, unit="kg"), help="end mass [kg]")
    ph.add_argument("--stiffness", type=A.number(0, lo_open=True, unit="N/m"),
                    help="spring k [N/m]")
    ph.add_argument("--tau", type=A.seconds, help="delay [s]")
    ph.add_argument("--Kd", type=A.number(unit="N s/m"), help="derivative gain [N s/m]")
    ph.add_argument("--Q", type=A.number(0, lo_open=True, unit="N"), help="force saturation [N]")
    p.add_argument("--kp", type=A.positive,
                   help="gain at which to evaluate the amplitude (kp or Kp, > 0)")
    p.add_argument(
        "--kp-ratio", type=A.positive, default=1.01,
        help="... or as a ratio to the critical gain (> 0)",
    )
    p.add_argument("--sweep", type=A.sweep(lo=0.0, lo_open=True),
                   help="ratio sweep LO:HI:N of the amplitude curve (e.g. 1:1.1:11; LO > 0, "
                   f"N <= {A.MAX_SWEEP})")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_run)


def _run(args: argparse.Namespace) -> int:
    from ..hopf import PdPhysical, pd_hopf, pd_hopf_amplitude

    phys_fields = (args.m1, args.m2, args.stiffness, args.tau, args.Kd, args.Q)
    if any(v is not None for v in phys_fields):
        if any(v is None for v in phys_fields):
            raise ModelError("physical mode: give all of --m1 --m2 --stiffness --tau --Kd --Q")
        phys = PdPhysical(args.m1, args.m2, args.stiffness, args.tau, args.Kd, args.Q)
        hp = phys.hopf()
        h = hp["dimensionless"]
        scale = phys.m1 / phys.tau**2  # Kp = kp * m1 / tau^2
        unit = "N/m"
    else:
        if None in (args.alpha, args.mu, args.kd, args.q):
            raise ModelError("give --alpha --mu --kd --q (dimensionless) or the physical set")
        h = pd_hopf(args.alpha, args.mu, args.kd, args.q)
        hp = None
        scale = 1.0
        unit = ""
    kp_cr = h.kp_cr * scale
    kp = args.kp if args.kp is not None else args.kp_ratio * kp_cr
    if not math.isfinite(kp):
        opt = "--kp" if args.kp is not None else "--kp-ratio"
        raise ModelError(f"{opt}: expected a finite gain, got {kp!r}")
    A1, A2 = pd_hopf_amplitude(h, kp / scale)
    out = {"hopf": h.to_dict(), "kp": kp, "A1": float(A1), "A2": float(A2)}
    if hp is not None:
        out["physical"] = {k: v for k, v in hp.items() if k != "dimensionless"}
    if args.sweep:
        import numpy as np

        lo, hi, n = args.sweep
        ratios = np.linspace(lo, hi, n)
        a1, a2 = pd_hopf_amplitude(h, ratios * h.kp_cr)
        out["sweep"] = [
            {"ratio": float(r), "kp": float(r * kp_cr), "A1": float(x), "A2": float(y)}
            for r, x, y in zip(ratios, a1, a2, strict=True)
        ]
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(
        f"Hopf point: omega = {h.omega:.7g} (dimensionless), kp_cr = {h.kp_cr:.7g}, "
        f"Re dl/dkp = {h.re_dl_dkp:.6g}, Delta = {h.delta:.6g} "
        f"({'supercritical' if h.supercritical else 'subcritical'})"
    )
    if hp is not None:
        ph = out["physical"]
        print(f"  physical: Kp_cr = {ph['Kp_cr']:.6g} N/m, f = {ph['frequency_hz']:.6g} Hz")
    print(f"  at kp = {kp:.7g} {unit}: A1 = {float(A1):.6g}, A2 = {float(A2):.6g}")
    for row in out.get("sweep", []):
        print(
            f"    {row['ratio']:.4f}  kp = {row['kp']:.6g}  "
            f"A1 = {row['A1']:.6g}  A2 = {row['A2']:.6g}"
        )
    return 0
