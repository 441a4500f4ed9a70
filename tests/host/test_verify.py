"""tauctl verify: passes on shipped scenarios, fails (exit 1, naming the mismatch) on a wrong one.

The full set of shipped scenarios runs in `make verify` (about 30 s); here a fast subset runs,
plus a deliberately wrong scenario whose firmware delay line is 6 samples shorter than the delay
the analysis assumes (loop.delay_compensation = 6 on a loop whose own latency is 2 samples).
"""

import json
from pathlib import Path

import numpy as np
import pytest
from tauctl import cli, sampled, scenario, simulate, verify
from tauctl.quantize import quantize

ROOT = Path(__file__).resolve().parents[2]
SCN = ROOT / "scenarios"


@pytest.mark.parametrize(
    "name",
    [
        "szaksz2021-pd-stable",
        "araujo2021-tc1-k",
        "ochoa2019-pr-table1-sigma6",
    ],
)
def test_verify_passes_on_shipped_scenario(name):
    v = verify.verify_scenario(scenario.load(SCN / f"{name}.toml"))
    assert v.passed, [c for c in v.checks if not c.passed]
    names = [c.name for c in v.checks]
    assert any("sampled vs continuous" in n for n in names)
    assert any("identified vs sampled" in n for n in names)
    assert any("settling time" in n for n in names)
    # the identified dominant root is the sampled one to 1 % (the check's own tolerance)
    s1 = v.sampled[0]
    best = min(v.identified, key=lambda z: abs(z - s1))
    assert abs(best.real - s1.real) <= 0.01 * abs(s1.real)
    assert abs(best.imag - s1.imag) <= 0.01 * abs(s1.imag) + 1e-9


def test_verify_passes_with_a_5000_sample_delay_line():
    # ochoa2019-pr-sigma-star-long-delay: the sigma* design time-scaled to tau = 0.5 s at 10 kHz
    # (the scenario's provenance). The sampled spectrum is the structured one (a 5009-state map);
    # the identified pair next to the split triple root is the sampled one to 1 % (the check's
    # tolerance); the triple's members are not observable in the experiment (noted, not judged)
    v = verify.verify_scenario(scenario.load(SCN / "ochoa2019-pr-sigma-star-long-delay.toml"))
    assert v.passed, [c for c in v.checks if not c.passed]
    pair = next(z for z in v.sampled if z.imag > 10.0)
    best = min(v.identified, key=lambda z: abs(z - pair))
    assert abs(best.real - pair.real) <= 0.01 * abs(pair.real)
    assert abs(best.imag - pair.imag) <= 0.01 * abs(pair.imag)


def test_verify_judges_the_split_triple_root_through_its_cluster_mean():
    # Ochoa Eqs. (57)-(59): a triple root at -sigma* = -28.5495; sampling splits it into a close
    # pair and a real root, which identification cannot separate reliably, so the group is
    # judged by its mean (to 1 %), as the spectrum engine reports multiple roots.
    v = verify.verify_scenario(scenario.load(SCN / "ochoa2019-pr-sigma-star.toml"))
    assert v.passed, [c for c in v.checks if not c.passed]
    ident = next(c for c in v.checks if c.name.startswith("identified vs sampled"))
    assert "mean of 3" in ident.detail
    sampled_mean = complex(np.mean(sorted(v.sampled, key=lambda z: abs(z + 28.55))[:3]))
    assert abs(sampled_mean.real + 28.5495) < 0.05  # the cluster mean barely moves


def test_friction_stage_settling_is_judged_on_a_step_on_the_slide():
    # Gupta et al.: from rest the LuGre stage sticks before it slides, which no linear model
    # predicts; verify's linear experiment is a small position step on the steady slide instead.
    sc = scenario.load(SCN / "gupta2020-pid-tdf-stable.toml")
    lin = verify.linear_regime(sc)
    assert lin.reference.kind == "ramp" and lin.reference.hold > 0 and lin.reference.amplitude > 0
    res = simulate.simulate(lin, quantize(lin))
    # the simulator's reference (C, sim_reference_eval) and the model's (Python) agree exactly
    ref = np.array([sampled.reference(lin, tk)[0] for tk in res.t])
    assert np.array_equal(res.col("ref"), ref)
    v = verify.verify_scenario(sc)
    assert v.passed, [c for c in v.checks if not c.passed]
    settle = next(c for c in v.checks if c.name.startswith("settling time"))
    assert "linear-regime run" in settle.name
    # The roots are identified from the start-up of the linear-regime run; the note states the
    # stage's velocity over that window, which for this design stays within 25 % of the sliding
    # speed the sampled model is linearised about (the velocity column of the run itself).
    note = next(n for n in v.notes if n.startswith("identification window"))
    start, end = v.traces["identification_window"]
    assert f"window {start:.4g} … {end:.4g} s" in note
    run = v.traces["lin"]
    xd = run.col("X_dot")[(run.t >= start) & (run.t <= end)]
    assert f"{xd.min():.3g} … {xd.max():.3g} m/s" in note
    v0 = sc.reference.velocity
    assert 0.75 * v0 < xd.min() and xd.max() < 1.25 * v0


def test_friction_stage_keeps_the_start_up_window_while_the_stage_slides():
    # gupta2020-pid-tdf-stable (Gupta et al. 2020, Table 1, T = 2.5): the start-up window's
    # velocity stays above half the sliding speed (0.00743 m/s of 0.00843, docs/design-tools.md),
    # so no slide experiment runs and the integrator's root -14.598 is identified there to 1 %.
    v = verify.verify_scenario(scenario.load(SCN / "gupta2020-pid-tdf-stable.toml"))
    assert v.passed, [c for c in v.checks if not c.passed]
    assert "slide" not in v.traces
    assert not any(n.startswith("slide experiment") for n in v.notes)
    real = next(z for z in v.sampled if abs(z.imag) < 1e-9)
    assert abs(real + 14.598) < 1e-3  # the sampled model's real root (verify's own spectrum)
    best = min(v.identified, key=lambda z: abs(z - real))
    assert abs(best.real - real.real) <= 0.01 * abs(real.real)
    assert abs(best.imag) <= 0.01 * abs(real.real)


def test_designed_pid_tdf_roots_are_identified_from_the_slide_experiment():
    # scenarios/gupta2020-pid-tdf-designed.toml is what `tauctl design
    # scenarios/gupta2020-pid-tdf-stable.toml --within 3 --objective robust --decay-min 20`
    # writes (its provenance; continuous -66.7084, sampled -69.2745 1/s). Its start-up window
    # lies in the stick-to-slide transition (stage velocity down to 0.00114 m/s); the slide
    # experiment (SLIDE_SETTLE / |Re s1| of sliding, then 5 % faster for 1 / |Re s1|) identifies
    # the sampled roots -69.27 and -79.17 +- 69.42j to verify's 1 %.
    sc = scenario.load(SCN / "gupta2020-pid-tdf-designed.toml")
    v = verify.verify_scenario(sc)
    assert v.passed, [c for c in v.checks if not c.passed]
    assert abs(v.sampled[0].real + 69.2745) < 1e-3
    assert any("stick-to-slide transition" in n for n in v.notes)
    run = v.traces["slide"]
    ex, _ranges = verify.slide_experiment(sc, v.sampled)
    # before the pulse the stage slides steadily (within 0.1 % of its speed: the start-up has
    # died out); in the identification window after the 5 % pulse it stays within 5 % of that
    # speed (no stick: the regime the sampled model is linearised about)
    t_pulse = ex.reference.t0 + ex.reference.hold
    xd = run.col("X_dot")
    before = (run.t > 0.8 * t_pulse) & (run.t < t_pulse)
    v0 = sc.reference.velocity
    assert np.all(np.abs(xd[before] - v0) < 1e-3 * v0)
    start, end = v.traces["identification_window"]
    assert start > t_pulse + ex.reference.rise
    window = (run.t >= start) & (run.t <= end)
    assert np.all(np.abs(xd[window] - v0) < 0.05 * v0)
    # the simulator's reference (C) and the model's (Python) agree exactly on the pulse
    ref = np.array([sampled.reference(ex, tk)[0] for tk in run.t])
    assert np.array_equal(run.col("ref"), ref)
    ident = next(c for c in v.checks if c.name.startswith("identified vs sampled"))
    assert "-69.274" in ident.detail and "-79.171 + 69.421j" in ident.detail


def test_verify_checks_hopf_amplitude_on_the_limit_cycle_scenario():
    # Szaksz-Stepan Eq. (48) at 1.01 kp_cr; the check compares at the sampled loop's kp_cr
    v = verify.verify_scenario(scenario.load(SCN / "szaksz2021-pd-hopf.toml"))
    hopf = [c for c in v.checks if "Hopf" in c.name]
    assert len(hopf) == 1 and hopf[0].passed, hopf
    a_sim, a_pred = v.traces["hopf"]
    assert abs(a_sim - a_pred) <= 0.02 * a_pred


def _wrong(tmp_path: Path) -> Path:
    text = (SCN / "szaksz2021-pd-stable.toml").read_text()
    text = text.replace('name = "szaksz2021-pd-stable"', 'name = "wrong-firmware-delay"')
    text = text.replace(
        "computation_delay = true", "computation_delay = true\ndelay_compensation = 6", 1
    )
    assert "delay_compensation = 6" in text
    p = tmp_path / "wrong.toml"
    p.write_text(text)
    return p


def test_verify_fails_with_exit_1_naming_the_mismatch_on_a_wrong_firmware_delay(tmp_path, capsys):
    rc = cli.main(["verify", str(_wrong(tmp_path)), "--json"])
    assert rc == 1
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert out["passed"] is False
    failed = [c["name"] for c in out["scenarios"][0]["checks"] if not c["passed"]]
    assert failed == ["sampled vs continuous (rate-derived bound)"]
    assert "FAIL wrong-firmware-delay: sampled vs continuous" in cap.err


def test_verify_writes_markdown_and_html_report(tmp_path, capsys):
    args = ["verify", str(SCN / "araujo2021-tc1-k.toml"), "--report", str(tmp_path / "r")]
    rc = cli.main([*args, "--figures"])
    assert rc == 0
    md = (tmp_path / "r" / "report.md").read_text()
    assert "araujo2021-tc1-k" in md and "| check | result | numbers |" in md
    assert "![araujo2021-tc1-k: root map](araujo2021-tc1-k-roots.png)" in md
    assert (tmp_path / "r" / "araujo2021-tc1-k-roots.png").stat().st_size > 1000
    html = (tmp_path / "r" / "report.html").read_text()
    assert "data:image/png;base64," in html
    assert "verify: 1 passed, 0 failed" in capsys.readouterr().out


def test_verify_rejects_an_invalid_scenario_before_running_any(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        (SCN / "szaksz2021-pd-stable.toml").read_text().replace("tau = 0.01", "tau = -1.0")
    )
    rc = cli.main(["verify", str(SCN / "araujo2021-tc1-k.toml"), str(bad)])
    assert rc == 2
    assert "controller.tau" in capsys.readouterr().err
