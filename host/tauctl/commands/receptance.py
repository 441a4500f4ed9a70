"""``tauctl receptance``: delayed receptance pole placement and robust (Ms) design."""

from __future__ import annotations

import argparse
import json

from ..errors import ModelError
from . import _args as A

__all__ = ["add_subparser"]


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "receptance",
        help="receptance pole placement with delays + robust Ms design (Araujo 2021 Eqs. 8, 12)",
        description=(
            "Plant from a scenario (any plant model), from --M --C --K --B (JSON matrices), or "
            "from a measured FRF (--frf CSV: omega|freq_hz, re_1, im_1, ...; fitted with --order). "
            "Assigns --poles (conjugates implied) with u = f'q'(t - tau_f) + g'q(t - tau_g), then "
            "optimises the null-space part for a sensitivity peak --ms under the Nyquist "
            "constraint (differential evolution), and checks the closed-loop spectrum."
        ),
    )
    p.add_argument(
        "scenario", nargs="?", help="scenario TOML (plant; delays from a receptance controller)"
    )
    p.add_argument("--frf", type=A.nonempty, help="measured H(jw)B as CSV")
    p.add_argument("--order", type=A.integer(1, 200),
                   help="FRF fit order (2N for N coordinates)")
    for m in ("M", "C", "K", "B"):
        p.add_argument(f"--{m}", help=f"{m} as JSON (e.g. [[1,0],[0,1]])")
    p.add_argument(
        "--poles", required=True, help="poles to assign, comma-separated (e.g. -5+38.177j)"
    )
    p.add_argument("--tau-f", type=A.number(0.0, unit="s"),
                   help="velocity-path delay [s] (total loop delay)")
    p.add_argument("--tau-g", type=A.number(0.0, unit="s"),
                   help="position-path delay [s] (total loop delay)")
    p.add_argument("--ms", type=A.number(1.0, lo_open=True), default=2.0,
                   help="target sensitivity peak Ms (> 1)")
    p.add_argument("--no-robust", action="store_true", help="only the Eq. (8) placement (k0)")
    p.add_argument(
        "--dominant", action="store_true", help="also require the assigned poles to dominate"
    )
    p.add_argument("--dominance-margin", type=A.nonneg, default=0.0,
                   help="with --dominant [1/s]")
    p.add_argument(
        "--no-strict", action="store_true", help="Eq. (12) literally (no min|1+L| >= 1/Ms)"
    )
    p.add_argument("--bound", type=A.positive, help="search box half-width for kr")
    p.add_argument("--seed", type=A.integer(0, 2**32 - 1), default=1, help="optimizer seed")
    p.add_argument("--maxiter", type=A.integer(1, 100_000), default=100,
                   help="differential evolution generations")
    p.add_argument(
        "--popsize", type=A.integer(1, 1000), default=15,
        help="differential evolution population factor",
    )
    p.add_argument(
        "--margin", type=A.positive, default=10.0,
        help="spectrum listed down to min Re(poles) - margin",
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_run)


#: Largest plant given as matrices (the receptance fit and the Nyquist grid grow with n^2).
MAX_MATRIX_N = 64


def _matrix(text: str, name: str):
    try:
        val = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        msg = exc.msg if isinstance(exc, json.JSONDecodeError) else "nested too deeply"
        raise ModelError(f"--{name}: expected JSON, got {text[:80]!r} ({msg})") from None
    n = len(val) if isinstance(val, list) else 0
    if n > MAX_MATRIX_N:
        raise ModelError(f"--{name}: expected at most {MAX_MATRIX_N} rows (coordinates), got {n}")
    return val


def _source(args: argparse.Namespace):
    from ..receptance import FrfReceptance, StateSpaceReceptance

    given = [bool(args.scenario), bool(args.frf), args.M is not None]
    if sum(given) != 1:
        raise ModelError("plant: give exactly one of SCENARIO, --frf CSV, or --M --C --K --B")
    tau_f, tau_g = args.tau_f, args.tau_g
    if args.scenario:
        from ..models import linear_plant, loop_delays
        from ..scenario import load

        sc = load(args.scenario)
        rec = StateSpaceReceptance.from_plant(linear_plant(sc))
        label = f"scenario {sc.name} ({sc.plant.model})"
        if sc.controller is not None and sc.controller.kind == "receptance":
            ts, ta = loop_delays(sc)
            tau_f = sc.controller["tau_f"] + ts + ta if tau_f is None else tau_f
            tau_g = sc.controller["tau_g"] + ts + ta if tau_g is None else tau_g
    elif args.frf:
        if args.order is None:
            raise ModelError("--order: required with --frf (2N for N coordinates)")
        rec = FrfReceptance.from_csv(args.frf, args.order)
        label = f"FRF {args.frf} (fit order {args.order}, rel. rms error {rec.fit_rel_rms:.3g})"
    else:
        if None in (args.C, args.K, args.B):
            raise ModelError("--M --C --K --B: give all four")
        rec = StateSpaceReceptance.from_mechanical(
            _matrix(args.M, "M"), _matrix(args.C, "C"), _matrix(args.K, "K"), _matrix(args.B, "B")
        )
        label = "matrices M, C, K, B"
    if tau_f is None or tau_g is None:
        raise ModelError("--tau-f, --tau-g: required (or a scenario with a receptance controller)")
    return rec, label, tau_f, tau_g


def _roots_text(chk: dict) -> str:
    return ", ".join(f"{r['re']:.4f}{r['im']:+.4f}j" for r in chk["roots"] if r["im"] >= 0)


#: Most differential-evolution members (generations x population factor) one design may try.
MAX_DE_MEMBERS = 200_000


def _run(args: argparse.Namespace) -> int:
    import numpy as np

    if not args.no_robust and (args.maxiter + 1) * args.popsize > MAX_DE_MEMBERS:
        raise ModelError(f"--maxiter x --popsize: expected at most {MAX_DE_MEMBERS} "
                         f"differential-evolution members (each a spectrum and Nyquist check), "
                         f"got ({args.maxiter} + 1) x {args.popsize}")

    from ..receptance import place_poles, robust_design, spectrum_check

    rec, label, tau_f, tau_g = _source(args)
    poles = [x for x in args.poles.split(",") if x.strip()]
    pl = place_poles(rec, poles, tau_f, tau_g)
    f0, g0 = pl.gains()
    ol = rec.open_loop_poles()
    out = {
        "plant": {"source": label, "open_loop_poles": [[z.real, z.imag] for z in ol]},
        "placement": pl.to_dict(),
        "check_k0": spectrum_check(rec, f0, g0, tau_f, tau_g, poles, margin=args.margin).to_dict(),
    }
    if not args.no_robust:
        rd = robust_design(
            rec,
            pl,
            args.ms,
            bound=args.bound,
            seed=args.seed,
            maxiter=args.maxiter,
            popsize=args.popsize,
            strict=not args.no_strict,
            dominant=args.dominant,
            dominance_margin=args.dominance_margin,
        )
        out["robust"] = rd.to_dict()
        out["check"] = spectrum_check(
            rec, rd.f, rd.g, tau_f, tau_g, poles, margin=args.margin
        ).to_dict()
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"plant: {label}")
    print(
        "  open-loop poles: " + ", ".join(f"{z.real:.4f}{z.imag:+.4f}j" for z in ol if z.imag >= 0)
    )
    print(f"  delays: tau_f = {tau_f:g} s, tau_g = {tau_g:g} s")
    print(
        f"Eq. (8): f0 = {np.round(f0, 6).tolist()}, g0 = {np.round(g0, 6).tolist()} "
        f"(residual {pl.residual:.2g})"
    )
    c0 = out["check_k0"]
    print(
        f"  closed loop with k0: {_roots_text(c0)}; "
        f"stable {c0['stable']}, dominant {c0['dominant']}"
    )
    if "robust" in out:
        r, c = out["robust"], out["check"]
        print(
            f"Eq. (12), Ms target {r['ms_target']:g}: f = {np.round(r['f'], 6).tolist()}, "
            f"g = {np.round(r['g'], 6).tolist()}"
        )
        print(f"  achieved Ms = {r['ms']:.4f}, feasible {r['feasible']}, {r['nfev']} evaluations")
        print(
            f"  closed loop with k: {_roots_text(c)}; "
            f"stable {c['stable']}, dominant {c['dominant']}"
        )
        for u in c["unassigned_right_of_assigned"]:
            print(
                f"  note: unassigned root {u['re']:.4f}{u['im']:+.4f}j lies right of the "
                "assigned poles"
            )
    return 0
