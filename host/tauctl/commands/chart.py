"""``tauctl chart pd|pid-tdf``: stability charts by D-subdivision with root counts per region."""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from . import _args as A

__all__ = ["add_subparser"]

GRID = A.integer(8, 2000)
_MIN_AREA = 0.001  # regions listed in the text output: at least 0.1 % of the chart


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "chart", help="stability charts (D-subdivision, root count per region)"
    )
    sub = p.add_subparsers(dest="chart_kind", metavar="KIND", required=True)

    pd = sub.add_parser(
        "pd",
        help="collocated PD on the two-mass arm, (kp, kd) plane (Szaksz-Stepan Eqs. 12-15)",
    )
    pd.add_argument("--alpha", type=A.positive, required=True,
                    help="dimensionless delay tau sqrt(k/m2) (> 0)")
    pd.add_argument("--mu", type=A.positive, default=1.0, help="mass ratio m2/m1 (> 0)")
    pd.add_argument("--kp-range", type=A.interval(), default="-0.5:2", help="kp axis LO:HI")
    pd.add_argument("--kd-range", type=A.interval(), default="-1:3", help="kd axis LO:HI")
    pd.add_argument(
        "--alpha-sweep", type=A.sweep(lo=0.0, lo_open=True, max_n=10_000),
        help="also tabulate kp_max(alpha) over LO:HI:N (Fig. 6a) into the folder",
    )
    _common(pd)
    pd.set_defaults(func=_run_pd)

    pt = sub.add_parser(
        "pid-tdf",
        help="PID + time-delayed feedback on the LuGre stage, (T, K0) plane (Gupta Eqs. 22-25)",
    )
    pt.add_argument("--zeta", type=A.nonneg, default=0.2, help="damping ratio of the PD part")
    pt.add_argument("--ki", type=A.nonneg, default=0.1, help="dimensionless integral gain")
    for name, default, text in (
        ("sigma0", 110.0, "bristle stiffness"),
        ("sigma1", 1.37, "bristle damping"),
        ("sigma2", 0.0823, "viscous friction"),
        ("fs", 0.44, "static friction"),
        ("fc", 0.35, "Coulomb friction"),
        ("a", 2.5, "Stribeck slope"),
        ("v-rv", 0.1, "reference velocity"),
    ):
        pt.add_argument(
            f"--{name}", type=A.nonneg, default=default, help=f"{text} (Table 1: {default})"
        )
    pt.add_argument("--T-range", type=A.interval(lo=0.0), default="0:14",
                    help="delay axis LO:HI (LO >= 0)")
    pt.add_argument("--K0-range", type=A.interval(), default="0:1.5",
                    help="delay gain axis LO:HI")
    pt.add_argument("--K0", type=A.finite, default=0.5, help="list the Hopf points at this K0")
    _common(pt)
    pt.set_defaults(func=_run_pid_tdf)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--grid", type=GRID, default=161, help="grid points per axis (8..2000)")
    p.add_argument("--out", type=A.output, required=True,
                   help="output folder for PNG + CSV (created if missing; its parent must exist)")
    p.add_argument("--json", action="store_true", help="print JSON")


def _run_pd(args: argparse.Namespace) -> int:
    import numpy as np

    from ..charts import pd_alpha_cr1, pd_chart, pd_kp_max, write_chart
    from ..output import Transaction, output_dir
    from ..progress import progress_bar

    output_dir(args.out, "--out")  # refuse a bad folder before the work, not after
    km = pd_kp_max(args.alpha, args.mu)
    ch = pd_chart(
        args.alpha,
        args.mu,
        args.kp_range,
        args.kd_range,
        n=args.grid,
        progress=not args.json,
        kp_max=km if km is not None else False,
    )
    out = {
        **ch.summary(),
        "alpha_cr1": pd_alpha_cr1(args.mu),
        "kp_max": km.to_dict() if km else None,
    }
    rows = []
    if args.alpha_sweep:
        lo, hi, cnt = args.alpha_sweep
        alphas = np.linspace(lo, hi, cnt)
        bar = progress_bar(alphas.size, not args.json, "kp_max(alpha)")
        for a in alphas:
            k = pd_kp_max(float(a), args.mu)
            rows.append({"alpha": float(a), **(k.to_dict() if k else {"kp_max": None})})
            if bar:
                bar.update(1)
        if bar:
            bar.close()
    paths = write_chart(ch, args.out)  # the chart's CSVs and PNG: together or not at all
    if rows:
        with Transaction() as tx:  # the sweep's CSV and PNG: together or not at all
            path = Path(args.out) / f"pd_kp_max_mu{args.mu:g}.csv"
            fh = tx.open(path, "--out", newline="")
            w = csv.writer(fh)
            w.writerow(["alpha", "kp_max", "kd", "omega", "corner"])
            for r in rows:
                w.writerow(
                    [r["alpha"], r.get("kp_max"), r.get("kd"), r.get("omega"), r.get("corner")]
                )
            out["kp_max_sweep"] = {"csv": str(path), "rows": rows}
            png = Path(args.out) / f"pd_kp_max_mu{args.mu:g}.png"
            paths["kp_max_png"] = _plot_kp_max(rows, png, tx)
    out["files"] = paths
    _print(out, args.json)
    return 0


def _plot_kp_max(rows: list[dict], path: Path, tx) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    a = np.array([r["alpha"] for r in rows])
    k = np.array([r["kp_max"] if r["kp_max"] is not None else np.nan for r in rows], dtype=float)
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=120)
    try:
        ax.plot(a, k, "-", lw=1.2)
        ax.fill_between(a, 0, np.nan_to_num(k), where=np.isfinite(k), alpha=0.3,
                        color="#9fd89f")
        ax.set_xlabel("alpha")
        ax.set_ylabel("kp_max")
        ax.set_title("largest stabilizing kp (stabilizable alpha shaded)", fontsize=9)
        fig.tight_layout()
        fig.savefig(tx.open(path, "--out", binary=True), format="png")
    finally:
        plt.close(fig)
    return str(path)


def _run_pid_tdf(args: argparse.Namespace) -> int:
    from ..charts import PidTdfPlant
    from ..output import output_dir

    output_dir(args.out, "--out")
    n = args.grid
    plant = PidTdfPlant(
        zeta=args.zeta,
        ki=args.ki,
        sigma0=args.sigma0,
        sigma1=args.sigma1,
        sigma2=args.sigma2,
        fs=args.fs,
        fc=args.fc,
        a=args.a,
        v_rv=args.v_rv,
    )
    T_range = args.T_range
    with A.renamed("delay", "--T-range"):
        return _pid_tdf_chart(args, plant, T_range, n)


def _pid_tdf_chart(args, plant, T_range, n) -> int:
    from ..charts import pid_tdf_chart, pid_tdf_hopf, pid_tdf_omega1, write_chart

    hopf = pid_tdf_hopf(args.K0, plant, T_max=T_range[1])
    marks = {f"Hopf T={h.T:.4g}": (h.T, args.K0) for h in hopf[:4]}
    ch = pid_tdf_chart(
        plant,
        T_range,
        args.K0_range,
        n=n,
        progress=not args.json,
        marks=marks,
    )
    paths = write_chart(ch, args.out)
    out = {
        **ch.summary(),
        "files": paths,
        "coefficients": plant.coefficients(),
        "omega1": pid_tdf_omega1(plant),
        "hopf": {"K0": args.K0, "points": [h.to_dict() for h in hopf]},
    }
    _print(out, args.json)
    return 0


def _print(out: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(out, indent=2))
        return
    print(f"{out['name']}: stable fraction of the chart {out['stable_fraction']:.3f}")
    # regions are numbered from the largest down, so the listed ones are 1..k
    shown = [r for r in out["regions"] if r["area"] >= _MIN_AREA]
    for r in shown:
        print(
            f"  region {r['id']}: {r['count']} roots right of the line, "
            f"{100 * r['area']:.1f} % of the chart, e.g. ({r['x']:.4g}, {r['y']:.4g})"
        )
    if len(shown) < len(out["regions"]):
        rest = out["regions"][len(shown) :]
        print(
            f"  regions {rest[0]['id']}-{rest[-1]['id']}: slivers under {100 * _MIN_AREA:g} % "
            "of the chart each (in the JSON and the grid CSV)"
            if len(rest) > 1
            else f"  region {rest[0]['id']}: a sliver under {100 * _MIN_AREA:g} % of the chart"
        )
    if out.get("kp_max"):
        k = out["kp_max"]
        print(
            f"  kp_max = {k['kp_max']:.6g} at kd = {k['kd']:.6g} "
            f"(omega = {k['omega']:.6g}, corner: {k['corner']})"
        )
    if "alpha_cr1" in out:
        print(f"  alpha_cr1 = {out['alpha_cr1']:.6f}")
    if "hopf" in out:
        for h in out["hopf"]["points"][:6]:
            print(
                f"  Hopf at K0 = {out['hopf']['K0']:g}: T = {h['T']:.7g}, "
                f"omega = {h['omega']:.7g}, n = {h['n']}, "
                f"{'destabilising' if h['direction'] > 0 else 'stabilising'} as T grows"
            )
    for k, v in out["files"].items():
        print(f"  {k}: {v}")
