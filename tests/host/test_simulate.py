"""tauctl.simulate and `tauctl sim`: the native closed loop seen from the host."""

from __future__ import annotations

import ctypes
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose
from tauctl import budget, cli, native, output, scenario
from tauctl import simulate as S
from tauctl.errors import BudgetError, OutputError, ScenarioError, SimulationError
from tauctl.quantize import quantize

ROOT = Path(__file__).resolve().parents[2]


def _run(sc, **kw):
    """A scenario's run with its one firmware configuration (quantize -> simulate)."""
    from tauctl.quantize import quantize

    kind = sc.controller.kind if sc.controller is not None else "none"
    return S.simulate(sc, None if kind == "none" else quantize(sc), **kw)

FREE = """
schema = 1
name = "free-two-mass"
[plant]
model = "two_mass"
m1 = 1.0
m2 = 3.0
k = 10000.0
[controller]
kind = "none"
[loop]
rate = 1000.0
[reference]
kind = "none"
[initial]
q = [0.002, 0.0]
[sim]
duration = 2.0
substeps = 10
"""

PD = """
schema = 1
name = "pd-two-mass"
[plant]
model = "two_mass"
k = 2500.0
[controller]
kind = "pd"
kp = 1000.0
kd = 60.0
tau = 0.01
saturation = "tanh"
Q = 2000.0
[loop]
rate = 1000.0
computation_delay = true
[reference]
kind = "none"
[initial]
q = [0.01, 0.0]
[sim]
duration = 2.0
substeps = 4
"""


def _write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_sim_layout_mirror_matches_the_library_and_a_wrong_one_is_caught(monkeypatch):
    lib = native.load_library()
    assert lib.tausim_layout_count() > 100

    class _Bad(ctypes.Structure):  # tau_gain_t with the fields swapped
        _fields_ = [("s", ctypes.c_int8), ("m", ctypes.c_int32)]

    monkeypatch.setitem(native.MIRRORS, "tau_gain_t", _Bad)
    with pytest.raises(SimulationError, match="tau_gain_t"):
        native.check_layout(lib)


def test_sim_free_two_mass_matches_the_analytic_oscillation():
    # szaksz-stepan-2021 Eq. (1) with C = 0 and F = 0: the relative coordinate d = x1 - x2
    # oscillates at w = sqrt(k (1/m1 + 1/m2)) and the momentum stays 0 (closed form)
    r = _run(scenario.loads(FREE))
    assert r.status == "ok"
    assert r.data.shape == (2000, len(r.columns))
    w = math.sqrt(1.0e4 * (1.0 + 1.0 / 3.0))
    d = r.col("x1") - r.col("x2")
    assert_allclose(d, 0.002 * np.cos(w * r.t), rtol=0, atol=1e-9)  # analytic; RK4 at 0.1 ms
    assert_allclose(r.col("x1_dot") + 3.0 * r.col("x2_dot"), 0.0, atol=1e-12)
    assert np.all(r.col("u_cmd") == 0.0)
    assert r.firmware["loop_kind"] == "none"


def test_sim_pd_decay_rate_matches_the_sampled_spectrum():
    # Independent method: tauctl.sampled's exact one-period map of the same firmware loop
    # (ZOH, computation delay, integer delay line, difference velocity) with the quantizer's
    # gains gives the rightmost root; the simulated free response must decay at its real part.
    from tauctl import quantize, sampled

    scn = scenario.loads(PD)
    r = _run(scn)
    assert r.status == "ok" and r.summary()["faults"] == 0
    sp = sampled.sampled_spectrum(scn, quantize.quantize(scn))
    sigma = sp.abscissa
    assert -15.0 < sigma < -5.0
    x = r.col("x1")
    t = r.t
    win = [(0.6, 1.0), (1.4, 1.8)]
    amp = [np.max(np.abs(x[(t >= a) & (t < b)])) for a, b in win]
    rate = math.log(amp[1] / amp[0]) / 0.8
    assert_allclose(rate, sigma, rtol=0.05)  # peak envelope over 0.8 s vs tauctl.sampled


def test_sim_cli_writes_csv_and_json(tmp_path, capsys):
    src = _write(tmp_path, PD)
    out = tmp_path / "run.csv"
    assert cli.main(["sim", str(src), "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["status"] == "ok" and summary["rows"] == 2000
    lines = out.read_text().splitlines()
    head = lines[0].split(",")
    units = summary["units"]
    assert head == [f"{c} [{units[c]}]" if units[c] else c for c in summary["columns"]] + [
        "status_flags"
    ]
    assert lines[0].startswith(
        "t [s],x1 [m],x1_dot [m/s],x2 [m],x2_dot [m/s],meas_x1 [m],meas_x2 [m],ref [m],"
        "u_cmd [N],u_applied [N],status,status_flags"
    )
    assert len(lines) == 2001
    last = lines[-1].split(",")
    assert last[0] == "1.999"  # t = k / rate printed exactly, not 1.9990000000000001
    assert int(last[-2]) & (1 << 8)  # TAU_LOOP_STATUS_ENABLED
    assert "ENABLED" in last[-1].split("|")
    assert summary["firmware"]["controller"] == "pd"
    assert summary["firmware"]["delays"]["tau"]["samples"] == 10


def test_sim_csv_times_are_exact_and_values_round_trip(tmp_path):
    # Every t is the shortest decimal of k / rate; every other value reads back bit-exactly
    # (%.17g), so the CSV and the in-memory rows are the same numbers (the rows keep the
    # runner's t_k = k * Ts, within an ulp of k / rate).
    sc = scenario.loads(PD)
    path = tmp_path / "run.csv"
    with output.open_output(path, "--out") as fh:
        r = S.simulate(sc, quantize(sc), out=fh)
    lines = path.read_text().splitlines()[1:]
    assert len(lines) == r.rows == r.data.shape[0] == 2000
    for k, line in enumerate(lines):
        f = line.split(",")
        assert f[0] == repr(k / 1000.0).removesuffix(".0")  # Python's repr is the shortest
        vals = np.array([float(x) for x in f[1:-1]])
        assert np.array_equal(vals, r.data[k, 1:]), k
        assert abs(float(f[0]) - r.data[k, 0]) <= 2e-16 * k  # the runner's k * Ts
    assert all(line.split(",")[-1] == "|".join(
        name for b, name in sorted(native.status_flags().items()) if int(r.data[k, -1]) >> b & 1
    ) for k, line in enumerate(lines))


def test_sim_bounded_trace_is_uniformly_decimated_and_keeps_the_summary(tmp_path):
    sc = scenario.loads(PD)
    cfg = quantize(sc)
    full = S.simulate(sc, cfg)
    small = S.simulate(sc, cfg, trace_rows=300)
    assert full.rows == small.rows == 2000 and full.stride == 1
    assert small.stride == 8 and small.data.shape[0] == 250  # 2000 / 8: every 8th period
    assert np.array_equal(small.data, full.data[::8])
    assert np.array_equal(small.last, full.data[-1])
    sf, ss = full.summary(), small.summary()
    assert sf["final"] == ss["final"] and sf["u_cmd_max_abs"] == ss["u_cmd_max_abs"]
    assert sf["faults"] == ss["faults"] and ss["trace"] == {"rows": 250, "stride": 8}


def test_sim_refuses_a_run_whose_rows_do_not_fit_the_budget():
    sc = scenario.loads(PD)
    with budget.limit("1M"), pytest.raises(BudgetError, match=r"^duration: expected the rows"):
        S.simulate(sc, quantize(sc), duration=100.0)
    with pytest.raises(BudgetError, match="at most 4294967296 periods"):
        S.check_size(sc, duration=1e9, trace_rows=1000)


def test_sim_cli_divergence_exits_1_and_writes_nothing(tmp_path, capsys):
    # kp far past the stability boundary and no saturation: the state leaves +-bound
    text = PD.replace("kp = 1000.0", "kp = 5000.0").replace('saturation = "tanh"', "")
    text = text.replace("Q = 2000.0", "Q = 0.0").replace(
        "substeps = 4", "substeps = 4\nbound = 0.1"
    )
    text = text.replace("[controller]", "[actuator]\nlimit = 1.0e6\n[controller]")
    src = _write(tmp_path, text)
    out = tmp_path / "run.csv"
    assert cli.main(["sim", str(src), "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert "diverged at t =" in err and "no output file written" in err
    assert not out.exists()
    assert not any(p.name.startswith(".run.csv") for p in tmp_path.iterdir())
    r = _run(scenario.loads(text))
    assert r.status == "diverged" and 0 < r.data.shape[0] < 2000  # partial rows kept
    assert r.t_end < 2.0
    # the rows end at the start of the failing period: still inside the bound
    assert np.max(np.abs(r.data[:, 1:5])) <= 0.1


def test_sim_cli_invalid_scenario_exits_2_naming_the_field(tmp_path, capsys):
    src = _write(tmp_path, PD.replace("kp = 1000.0", 'kp = "fast"'))
    out = tmp_path / "run.csv"
    assert cli.main(["sim", str(src), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: controller.kp: expected")
    assert not out.exists()
    assert cli.main(["sim", str(ROOT / "scenarios" / "dde-lambert.toml")]) == 2
    assert "closed-loop" in capsys.readouterr().err


def test_sim_noise_is_seeded_and_quantization_is_in_counts():
    base = FREE.replace("[controller]", "[sensor]\nnoise_std = 1.0e-4\nseed = 7\n[controller]")
    a = _run(scenario.loads(base))
    b = _run(scenario.loads(base))
    c = _run(scenario.loads(base.replace("seed = 7", "seed = 8")))
    assert np.array_equal(a.data, b.data)
    assert not np.array_equal(a.col("meas_x1"), c.col("meas_x1"))
    noise = a.col("meas_x1") - a.col("x1")
    assert_allclose(np.std(noise), 1.0e-4, rtol=0.05)  # 2000 draws: std error 1.6 %
    enc = FREE.replace("[controller]", "[sensor]\nencoder_cpr = 4096.0\n[controller]")
    q = _run(scenario.loads(enc))
    counts = q.col("meas_x1") * 4096.0
    assert_allclose(counts, np.round(counts), atol=1e-9)
    assert np.all(q.col("meas_x1") <= q.col("x1") + 1e-15)  # floor: an incremental count


def test_sim_stream_write_failure_names_the_output(tmp_path):
    sc = scenario.loads(FREE)
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full")
    with pytest.raises(OutputError, match="No space left"), \
            output.open_output("/dev/full", "--out") as fh:
        S.simulate(sc, None, out=fh)


def test_sim_rejects_a_bare_dde():
    with pytest.raises(ScenarioError, match="closed-loop"):
        _run(scenario.load(ROOT / "scenarios" / "dde-lambert.toml"))


@pytest.mark.parametrize(
    "path", sorted(p.name for p in (ROOT / "scenarios").glob("*.toml") if "dde" not in p.name)
)
def test_sim_shipped_scenarios_run_without_fault(path):
    scn = scenario.load(ROOT / "scenarios" / path)
    r = _run(scn, duration=min(0.5, scn.sim.duration))
    assert r.status == "ok"
    assert r.summary()["faults"] == 0
    assert np.all(np.isfinite(r.data))
