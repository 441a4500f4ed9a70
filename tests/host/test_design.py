"""tauctl.design: fixed-structure spectral-abscissa design on the continuous DDE and on the
firmware's quantized sampled loop (the targets of docs/design-tools.md)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose
from tauctl import design, scenario, verify
from tauctl.charts import pd_quasipolynomial
from tauctl.errors import ModelError, ScenarioError
from tauctl.models import closed_loop, linear_plant
from tauctl.quantize import quantize
from tauctl.receptance import StateSpaceReceptance, loop_gain, nyquist_metrics
from tauctl.rootcount import count_roots_batch
from tauctl.sampled import sampled_spectrum
from tauctl.spectrum import rightmost_roots
from tauctl.tune_pr import pr_chain_polynomials, tune_pr

ROOT = Path(__file__).resolve().parents[2]
SC = ROOT / "scenarios"


def _load(name):
    return scenario.load(SC / f"{name}.toml")


# ------------------------------------------------------------------ the pieces
def test_true_rightmost_root_is_not_the_cluster_mean():
    # Near sigma* the certified engine reports the three rightmost roots as one triple root
    # (their mean, multiple_tol 1e-5); kr 1e-7 above kr* the rightmost member lies ~0.9 %
    # to the right of that mean. The design's objective must see the member.
    sc = _load("ochoa2019-pr-sigma-star")
    sc = scenario.with_controller_params(sc, {"kr": sc.controller["kr"] * (1 + 1e-7)})
    spec = rightmost_roots(closed_loop(sc), count=5)
    assert spec.roots[0].multiplicity == 3
    mean = spec.abscissa
    alpha, s, _ = design.continuous_abscissa(sc)
    fast = design.fast_rightmost(closed_loop(sc), 30)
    assert alpha > mean + 0.005 * abs(mean)
    assert_allclose(fast[0].real, alpha, rtol=1e-6)  # two independent resolutions agree
    # the members' mean is the engine's mean (Hankel pencil vs contour moments)
    assert_allclose(np.mean(np.sort_complex(fast)[-3:].real), mean, rtol=1e-3)


def test_return_difference_is_araujo_eq11_and_ms_gradient_matches_differences():
    sc = _load("araujo2021-tc1-k")
    w = np.concatenate([[0.0], np.logspace(-2, 3.5, 20000)])
    rec = StateSpaceReceptance.from_plant(linear_plant(sc))
    p = sc.controller.params
    L = loop_gain(rec.hb_grid(w), w, np.array(p["f"]), np.array(p["g"]), p["tau_f"], p["tau_g"])
    ms, wst = design.sensitivity_peak(sc)
    # the verification's Ms (Eq. 11 on its grid) <= ours (grid + refinement), to 1e-6
    ms_grid = 1.0 / nyquist_metrics(L)[0]
    assert ms_grid <= ms * (1 + 1e-12) and ms == pytest.approx(ms_grid, rel=1e-6)
    fps = design._free_parameters(sc, design.parse_free(sc, "f,g"), None, None)
    p0 = np.array([f.start for f in fps])
    g = design._min_rd_gradient(sc, fps, p0, wst)
    fd = []
    for i in range(4):
        h = 1e-6 * abs(p0[i])
        e = np.zeros(4)
        e[i] = h
        up = 1 / design.sensitivity_peak(design._with(sc, fps, p0 + e))[0]
        dn = 1 / design.sensitivity_peak(design._with(sc, fps, p0 - e))[0]
        fd.append((up - dn) / (2 * h))
    assert_allclose(g, fd, rtol=1e-4)  # Danskin derivative vs central differences


def test_root_gradient_matches_central_differences():
    sc = _load("szaksz2021-pd-stable")
    fps = design._free_parameters(sc, design.parse_free(sc, "kp,kd"), None, None)
    p0 = np.array([f.start for f in fps])
    a0, s0, _ = design.continuous_abscissa(sc)
    g = design._root_gradient(sc, fps, p0, s0)
    for i in range(2):
        h = 1e-5 * p0[i]
        e = np.zeros(2)
        e[i] = h
        up = design.continuous_abscissa(design._with(sc, fps, p0 + e))[0]
        dn = design.continuous_abscissa(design._with(sc, fps, p0 - e))[0]
        assert g[i] == pytest.approx((up - dn) / (2 * h), rel=1e-5)


@pytest.mark.parametrize("name", ["szaksz2021-pd-stable", "araujo2021-tc1-k"])
def test_delay_margin_is_where_the_spectrum_crosses(name):
    # independent check: the certified spectrum with the margin added as an actuation delay
    import dataclasses

    sc = _load(name)
    dm = design.delay_margin(sc)
    assert 0 < dm < 1

    def alpha(k):
        act = dataclasses.replace(sc.actuator, delay=sc.actuator.delay + k * dm)
        return design.continuous_abscissa(dataclasses.replace(sc, actuator=act))[0]

    assert alpha(0.99) < 0 < alpha(1.01)


def test_sampled_abscissa_is_the_pipelines_rightmost_eigenvalue():
    sc = _load("gupta2020-pid-tdf-stable")
    a, _ = design.sampled_abscissa(sc)
    ss = sampled_spectrum(sc, quantize(sc), count=2)
    r = ss.roots[0]
    assert r.re - 1e-9 <= a <= r.re + r.spread + 1e-9


# ------------------------------------------------------------------ targets
@pytest.fixture(scope="module")
def pr_design():
    # Cold: the first start is the paper's Table 1 sigma = 2 point (kr 3.5e7, tau 6.767 ms),
    # five more are seeded random points within a factor 3 of it.
    return design.design(_load("ochoa2019-pr-table1-sigma2"), "kr,tau", starts=6, seed=1)


def test_pr_reaches_sigma_star_from_cold_starts(pr_design):
    # Ochoa-Ortega et al. 2019 Eqs. (57)-(59): sigma* = 28.5495347 1/s, tau* = 0.0349217 s,
    # kr* = 3.3305e7; tune_pr's closed form is the independent reference. Tolerance 0.1 %.
    p, q = pr_chain_polynomials(4.5e7, [5.7e4, 80.0])
    ref = tune_pr(p, q, spectrum_count=0)
    assert ref.sigma == pytest.approx(28.5495347, rel=1e-7)
    d = pr_design
    assert d.continuous_abscissa == pytest.approx(-ref.sigma, rel=1e-3)
    kr, tau = d.continuous_params
    assert kr == pytest.approx(ref.kr, rel=1e-3) and tau == pytest.approx(ref.tau, rel=1e-3)
    reached = [s for s in d.starts if abs(s.abscissa + ref.sigma) <= 1e-3 * ref.sigma]
    assert len(reached) >= 5
    # three roots share the real part at the optimum (the triple root of Prop. 2)
    assert d.active_multiplicity == 3
    # the firmware's loop: 10 kHz, quantized gains, integer delay; stable and close to sigma*
    assert d.passed and d.sampled_abscissa < -0.95 * ref.sigma


@pytest.fixture(scope="module")
def receptance_design():
    return design.design(_load("araujo2021-tc1-k"), "f,g", ms_max=1.75, starts=2, seed=1)


def test_receptance_tc1_twice_the_papers_decay_within_ms(receptance_design):
    # Araujo et al. 2021 Sec. 4.2.1: the robust design has its rightmost pair at -5.009 on the
    # literal Table 1 model (scenario notes); the target is -10 1/s or better with Ms <= 1.75.
    # The continuous optimum and the firmware's sampled loop at the design both reach it.
    d = receptance_design
    assert d.continuous_abscissa <= -10.0 and d.sampled_abscissa <= -10.0
    sc_c = design._with(d.scenario, d.free, np.array(d.continuous_params))
    assert design.sensitivity_peak(sc_c)[0] <= 1.75
    sc = d.scenario
    w = np.concatenate([[0.0], np.logspace(-2, 3.5, 20000)])  # the verification's grid
    rec = StateSpaceReceptance.from_plant(linear_plant(sc))
    p = sc.controller.params
    L = loop_gain(rec.hb_grid(w), w, np.array(p["f"]), np.array(p["g"]), p["tau_f"], p["tau_g"])
    assert 1.0 / nyquist_metrics(L)[0] <= 1.75
    assert d.ms <= 1.75 and d.passed


@pytest.fixture(scope="module")
def pid_design():
    # `tauctl design gupta2020-pid-tdf-stable.toml --within 3 --objective robust --decay-min 20`:
    # the smallest sensitivity peak among the points with abscissa <= -20 1/s.
    return design.design(
        _load("gupta2020-pid-tdf-stable"),
        within=3.0,
        objective="robust",
        decay_min=20.0,
        starts=4,
        seed=1,
    )


def test_pid_tdf_gupta_within_a_factor_3(pid_design, tmp_path):
    # Gupta, Wang and Barry 2020 stage, shipped stable point -5.93 +- 163.3j; target: a design
    # within a factor 3 of the shipped values whose continuous abscissa is -20 1/s or better and
    # whose quantized sampled loop is within 10 % of it, both at the written design.
    d = pid_design
    src = SC / "gupta2020-pid-tdf-stable.toml"
    shipped = scenario.load(src).controller.params
    for fp, v in zip(d.free, d.sampled_params, strict=True):
        assert shipped[fp.name] / 3 <= v <= shipped[fp.name] * 3
    out = design.write_design(d, src.read_text(encoding="utf-8"), tmp_path / "pid.toml")
    sc = scenario.load(out)
    a_c = design.continuous_abscissa(sc)[0]  # certified engine, members resolved
    a_s = sampled_spectrum(sc, quantize(sc), count=4).roots[0].re  # quantize, then sample
    assert a_c <= -20.0 and a_s <= -20.0
    assert abs(a_s - a_c) <= 0.1 * abs(a_c)
    assert a_c == pytest.approx(d.design_continuous_abscissa, rel=1e-6)
    assert d.passed and d.ms < 2.0
    # On the written file, verify's spectral and settling checks pass: the sampled roots lie
    # within the rate-derived bound of the continuous ones, and the firmware's settling on the
    # step on the slide is within 5 % of the linear prediction; its roots are identified to 1 %
    # from verify's slide experiment (its start-up window nearly sticks: docs/verification.md).
    v = verify.verify_scenario(sc)
    assert v.passed, [c for c in v.checks if not c.passed]
    checks = {c.name.split(" (")[0]: c for c in v.checks}
    assert checks["sampled vs continuous"].passed, checks["sampled vs continuous"].detail
    settle = next(c for c in v.checks if c.name.startswith("settling time"))
    assert settle.passed, settle.detail


def test_pid_tdf_sampled_stage_follows_the_optimum_along_a_bound():
    # Maximal decay on the same stage within a factor 3: the continuous optimum is a point where
    # four roots share the abscissa, with ki on its bound. The sampled stage refines the gains
    # on the firmware's loop at integer T; it must move along the active bound (evaluated at the
    # projection) to get within 1 % of the continuous optimum (stuck at the bound: 15 % short).
    d = design.design(_load("gupta2020-pid-tdf-stable"), within=3.0, starts=4, seed=1)
    assert d.continuous_abscissa <= -20.0 and d.active_multiplicity >= 2 and d.passed
    assert abs(d.sampled_abscissa - d.continuous_abscissa) <= 0.01 * abs(d.continuous_abscissa)
    shipped = _load("gupta2020-pid-tdf-stable").controller.params
    for fp, v in zip(d.free, d.sampled_params, strict=True):
        assert shipped[fp.name] / 3 <= v <= shipped[fp.name] * 3


def test_pd_maximal_decay_on_the_d_subdivision_chart():
    # Szaksz and Stepan 2021 Eq. (12), alpha = 0.5, mu = 1 (the shipped stable scenario's plant).
    d = design.design(_load("szaksz2021-pd-stable"), "kp,kd", starts=4, seed=1)
    ch, info = design.pd_design_chart(d, n=41)
    assert info["alpha"] == pytest.approx(0.5) and info["mu"] == pytest.approx(1.0)
    assert info["region_count"] == 0 and info["count_0"] == 0  # inside the stable region
    assert info["count_inside"] == 0 and info["count_beyond"] >= 1  # decay rate, exact counts
    assert "design (max decay)" in ch.marks
    # Maximal: no point of a fine grid over the stable region beats it by 1 % (exact counts
    # right of Re l = -1.01 sigma tau, an independent method: argument principle).
    stable = ch.counts == 0
    xx, yy = np.meshgrid(ch.x, ch.y, indexing="xy")
    kp, kd = xx[stable], yy[stable]
    a2 = info["alpha"] ** 2
    c0 = np.broadcast_to(np.array([1.0, 0.0, a2 * (1 + info["mu"]), 0.0, 0.0]), (kp.size, 5))
    c1 = np.stack([kd, kp, a2 * kd, a2 * kp], axis=1)
    counts = count_roots_batch([c0, c1], [0.0, 1.0], c=-1.01 * info["decay_tau"])
    assert np.all(counts != 0)
    q = pd_quasipolynomial(info["kp"], info["kd"], 0.5, 1.0)
    assert q is not None


def test_design_is_deterministic_for_a_seed():
    sc = _load("szaksz2021-pd-stable")
    a = design.design(sc, "kp,kd", starts=2, seed=5, workers=2)
    b = design.design(sc, "kp,kd", starts=2, seed=5, workers=1)
    assert a.continuous_params == b.continuous_params
    assert a.sampled_params == b.sampled_params


# ------------------------------------------------------------------ output and errors
def test_written_scenario_reads_back_and_leaves_no_temporary(tmp_path):
    src = SC / "szaksz2021-pd-stable.toml"
    d = design.design(scenario.load(src), "kp,kd", starts=1)
    out = design.write_design(d, src.read_text(encoding="utf-8"), tmp_path / "pd.toml")
    back = scenario.load(out)
    assert back.controller["kp"] == d.scenario.controller["kp"]
    assert back.controller["kd"] == d.scenario.controller["kd"]
    assert sorted(os.listdir(tmp_path)) == ["pd.toml"]


def test_bad_free_parameter_is_an_error_naming_it():
    sc = _load("szaksz2021-pd-stable")
    with pytest.raises(ScenarioError, match=r"--free: expected parameters of the pd law .*'kr'"):
        design.design(sc, "kp,kr")
    with pytest.raises(ScenarioError, match="--ms-max"):
        design.design(sc, "kp", ms_max=1.0)
    with pytest.raises(ScenarioError, match="bounds of kp"):
        design.design(sc, "kp", bounds={"kp": (5.0, 5.0)})


def test_no_stabilising_point_is_an_error():
    # kp fixed far beyond the stable region's kp_max = 0.4148 (dimensionless; here 10x the
    # shipped 0.2): no kd in [0, 200] N s/m stabilises.
    sc = scenario.with_controller_params(_load("szaksz2021-pd-stable"), {"kp": 40000.0})
    with pytest.raises(ModelError, match="no stabilising point found"):
        design.design(sc, "kd", bounds={"kd": (0.0, 200.0)}, starts=2)


def _cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "tauctl", *args], capture_output=True, text=True, timeout=600
    )


def test_cli_json_history_and_exit_codes(tmp_path):
    out = tmp_path / "d.toml"
    r = _cli(
        "design",
        str(SC / "szaksz2021-pd-stable.toml"),
        "--free",
        "kp,kd",
        "--starts",
        "2",
        "--json",
        "--out",
        str(out),
    )
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["written"] == str(out) and out.exists()
    hist = res["starts"][0]["history"]
    assert len(hist) > 3 and hist[-1]["f"] <= hist[0]["f"]
    assert set(hist[0]) >= {"phase", "f", "params", "nfev"}
    bad = _cli("design", str(SC / "szaksz2021-pd-stable.toml"), "--free", "T")
    assert bad.returncode == 2 and bad.stderr.startswith("error: --free")
    assert "Traceback" not in bad.stderr
