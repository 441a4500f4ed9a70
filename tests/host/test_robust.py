"""tauctl robust: [uncertainty] and [timing] in the scenario, the sampling pipeline, statistics,
the Dask engine (a worker killed mid-run), and the jitter and delay margins."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from tauctl import scenario
from tauctl.errors import ScenarioError

ROOT = Path(__file__).resolve().parents[2]
SCN = ROOT / "scenarios"
PD = SCN / "szaksz2021-pd-stable.toml"


def _with(path: Path, extra: str) -> str:
    """The scenario's text without its own [uncertainty] table, plus ``extra``."""
    text = path.read_text()
    cut = text.find("\n[uncertainty]")
    return (text if cut < 0 else text[:cut]) + "\n" + extra


# ----------------------------------------------------------------------------- [timing]
def test_timing_defaults_and_values():
    sc = scenario.load(PD)
    assert not sc.timing.active
    sc = scenario.loads(_with(PD, "[timing]\nact_jitter = 1e-3\nmiss_prob = 0.01\nseed = 4\n"))
    assert sc.timing == scenario.Timing(0.0, 1e-3, 0.01, 4)
    assert sc.timing.active


@pytest.mark.parametrize(
    "body, field",
    [
        ("sense_jitter = -1e-4", "timing.sense_jitter"),
        ("act_jitter = 0.03", "timing.act_jitter"),  # 300 periods at 10 kHz > 256
        ("miss_prob = 1.0", "timing.miss_prob"),
        ("jitter = 1e-3", "timing.jitter"),
        ("seed = -1", "timing.seed"),
    ],
)
def test_timing_errors_name_the_field(body, field):
    with pytest.raises(ScenarioError) as exc:
        scenario.loads(_with(PD, "[timing]\n" + body + "\n"))
    assert exc.value.field == field


# ----------------------------------------------------------------------------- [uncertainty]
UNC = """
[uncertainty]
seed = 7
[uncertainty.plant]
m1 = { dist = "uniform", rel = 0.05 }
k = { dist = "normal", sigma = 50.0 }
[uncertainty.sensor]
delay = [0.0, 1e-4, 2e-4]
[uncertainty.controller]
kp = { dist = "uniform", abs = 100.0 }
tau = { dist = "normal", rel = 0.02 }
"""


def test_uncertainty_fields_sorted_with_nominals_and_bounds():
    sc = scenario.loads(_with(PD, UNC))
    u = sc.uncertainty
    assert u.seed == 7
    assert [d.field for d in u.fields] == [
        "controller.kp",
        "controller.tau",
        "plant.k",
        "plant.m1",
        "sensor.delay",
    ]
    by = {d.field: d for d in u.fields}
    assert (by["plant.m1"].lo, by["plant.m1"].hi) == pytest.approx((0.95, 1.05), rel=1e-15)
    assert by["controller.kp"].lo == 1900.0 and by["controller.kp"].hi == 2100.0
    assert by["controller.tau"].sigma == pytest.approx(2e-4, rel=1e-15)
    assert by["sensor.delay"].values == (0.0, 1e-4, 2e-4)
    assert "uncertainty" not in u.document and u.document["plant"]["k"] == 2500.0
    # the nominal scenario is unchanged by the table
    assert sc.plant["m1"] == 1.0


@pytest.mark.parametrize(
    "table, body, field",
    [
        ("plant", "mass = [1.0]", "uncertainty.plant.mass"),
        ("plant", 'm1 = { dist = "uniform", rel = 1.5 }', "uncertainty.plant.m1.rel"),
        ("plant", 'm1 = { dist = "uniform" }', "uncertainty.plant.m1"),
        ("plant", 'm1 = { dist = "uniform", rel = 0.1, abs = 0.1 }', "uncertainty.plant.m1"),
        ("plant", 'm1 = { dist = "gamma", rel = 0.1 }', "uncertainty.plant.m1.dist"),
        ("plant", 'm1 = { dist = "normal", sigma = 2.0 }', "uncertainty.plant.m1.sigma"),
        ("plant", 'm1 = { dist = "normal", sigma = -2.0 }', "uncertainty.plant.m1.sigma"),
        ("plant", "m1 = [1.0, -1.0]", "uncertainty.plant.m1[1]"),
        ("plant", "m1 = []", "uncertainty.plant.m1"),
        ("plant", "m1 = 1.0", "uncertainty.plant.m1"),
        ("plant", 'C = { dist = "uniform", rel = 0.1 }', "uncertainty.plant.C.rel"),
        ("sensor", "noise_std = [0.0]", "uncertainty.sensor.noise_std"),
        ("controller", "kr = [1.0]", "uncertainty.controller.kr"),
        ("controller", 'tau = { dist = "uniform", abs = 0.02 }', "uncertainty.controller.tau.abs"),
        ("loop", "rate = [1.0]", "uncertainty.loop"),
    ],
)
def test_uncertainty_errors_name_the_field(table, body, field):
    with pytest.raises(ScenarioError) as exc:
        scenario.loads(_with(PD, f"[uncertainty.{table}]\n{body}\n"))
    assert exc.value.field == field


def test_uncertainty_vector_and_linear_entries():
    rec = scenario.loads(
        _with(SCN / "araujo2021-tc1-k.toml", '[uncertainty.controller]\n"f[1]" = [0.0, 1.0]\n')
    )
    assert rec.uncertainty.fields[0].field == "controller.f[1]"
    with pytest.raises(ScenarioError) as exc:
        scenario.loads(
            _with(SCN / "araujo2021-tc1-k.toml", '[uncertainty.controller]\n"f[5]" = [0.0]\n')
        )
    assert exc.value.field == "uncertainty.controller.f[5]"
    lin = """schema = 1
name = "lin"
[plant]
model = "linear"
M = [[1.0]]
K = [[4.0]]
B = [1.0]
[controller]
kind = "pd"
kp = 1.0
kd = 1.0
tau = 0.01
[loop]
rate = 1000.0
[uncertainty.plant]
"K[0][0]" = { dist = "uniform", rel = 0.1 }
"""
    d = scenario.loads(lin).uncertainty.fields[0]
    assert (d.field, d.nominal) == ("plant.K[0][0]", 4.0)


def test_uncertainty_draws_truncated_normal_inside_the_domain():
    sc = scenario.loads(_with(PD, '[uncertainty.plant]\nm1 = { dist = "normal", sigma = 1.0 }\n'))
    d = sc.uncertainty.fields[0]
    rng = np.random.default_rng(0)
    x = np.array([d.draw(rng) for _ in range(2000)])
    assert x.min() > 0.0
    # truncated at 0 (1 sigma below the mean): the mean is shifted up by phi(1)/(1 - Phi(-1))
    # = 0.2876 sigma (normal truncated below, closed form)
    assert x.mean() == pytest.approx(1.2876, abs=0.05)


# ----------------------------------------------------------------------------- sampling, stats
@pytest.fixture
def pd_unc(tmp_path) -> Path:
    p = tmp_path / "pd-unc.toml"
    p.write_text(
        _with(
            PD,
            "[uncertainty]\nseed = 3\n[uncertainty.plant]\n"
            'm1 = { dist = "uniform", rel = 0.05 }\nk = { dist = "uniform", rel = 0.05 }\n'
            '[uncertainty.controller]\nkp = { dist = "normal", rel = 0.05 }\n',
        )
    )
    return p


def test_sample_depends_only_on_seed_and_index(pd_unc):
    from tauctl import robust

    sc = scenario.load(pd_unc)
    assert robust.sample_values(sc, 5) == robust.sample_values(sc, 5)
    assert robust.sample_values(sc, 5) != robust.sample_values(sc, 6)
    sc_i, vals = robust.sample_scenario(sc, 5)
    assert (sc_i.controller["kp"], sc_i.plant["k"], sc_i.plant["m1"]) == vals
    assert sc_i.name == "szaksz2021-pd-stable-sample5" and sc_i.uncertainty is None
    other = scenario.loads(pd_unc.read_text().replace("seed = 3", "seed = 4"))
    assert robust.sample_values(other, 5) != vals


def test_clopper_pearson_reference_values():
    from tauctl.robust import clopper_pearson

    # k = 0 and k = n have closed forms: [0, 1 - (a/2)^(1/n)] and [(a/2)^(1/n), 1]
    assert clopper_pearson(0, 10) == (0.0, pytest.approx(1 - 0.025**0.1, rel=1e-12))
    assert clopper_pearson(10, 10) == (pytest.approx(0.025**0.1, rel=1e-12), 1.0)
    # k = 5 of n = 10: [0.1871, 0.8129] (Clopper & Pearson 1934 charts; symmetric in k, n - k)
    lo, hi = clopper_pearson(5, 10)
    assert lo == pytest.approx(0.187086, abs=1e-6) and hi == pytest.approx(1 - lo, abs=1e-12)


def test_run_in_process_statistics_and_worst_file_reproduces(pd_unc, tmp_path):
    from tauctl import robust
    from tauctl.quantize import quantize
    from tauctl.sampled import sampled_spectrum

    sc = scenario.load(pd_unc)
    res = robust.run(sc, 12, workers=0, worst_count=2)
    d = res.as_dict(engine=False)
    assert d["samples"] == 12 and [s.index for s in res.samples] == list(range(12))
    assert d["stability"]["stable"] == sum(s.stable for s in res.samples)
    a = res.abscissae()
    assert d["abscissa"]["max"] == a.max() and sum(d["abscissa"]["histogram"]["counts"]) == 12
    worst = res.worst()
    assert [w.abscissa for w in worst] == sorted(a, reverse=True)[:2]
    sens = d["sensitivity"]
    assert [r["rank"] for r in sens] == [1, 2, 3]
    assert abs(sens[0]["src"]) >= abs(sens[1]["src"]) >= abs(sens[2]["src"])
    # the worst sample, written as a scenario file, runs the same firmware loop
    path = robust.write_sample(sc, worst[0], tmp_path / "worst")
    again = scenario.load(path)
    assert again.uncertainty is None
    assert sampled_spectrum(again, quantize(again)).abscissa == worst[0].abscissa


def _cli(capsys, *argv):
    from tauctl.cli import main

    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.err


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--samples", "0"], "error: --samples: expected an integer >= 1, got 0"),
        (["--samples", "x"], "error: --samples: expected an integer >= 1, got 'x'"),
        (["--samples", "4", "--workers", "0"], "error: --workers: expected an integer >= 1"),
        (["--samples", "4", "--scheduler", "nowhere"], "error: --scheduler: expected a scheduler"),
    ],
)
def test_cli_errors(pd_unc, argv, message, capsys):
    code, err = _cli(capsys, "robust", str(pd_unc), *argv)
    assert code == 2 and err.startswith(message), err


def test_cli_needs_an_uncertainty_table(capsys):
    code, err = _cli(capsys, "robust", str(SCN / "ochoa2019-fs.toml"), "--samples", "3")
    assert code == 2 and err.startswith("error: uncertainty: expected"), err


# ----------------------------------------------------------------------------- the engine
def test_cluster_result_survives_a_killed_worker(pd_unc):
    """A scheduler and two worker processes; one worker is killed after the first task has
    come back (the client's progress callback): the lost tasks run again on the other worker and
    the result is identical to the in-process one."""
    import json
    import os
    import signal
    import subprocess
    import sys

    from distributed import Client
    from tauctl import robust

    dask = str(Path(sys.executable).with_name("dask"))
    env = dict(os.environ, DASK_DISTRIBUTED__WORKER__DAEMON="False")
    sched = subprocess.Popen(
        [dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"],
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    procs = [sched]
    try:
        addr = None
        for line in sched.stderr:  # readiness: the scheduler prints its address
            if "Scheduler at:" in line:
                addr = line.split("Scheduler at:")[1].strip()
                break
        assert addr and addr.startswith("tcp://127.0.0.1:")
        workers = [
            subprocess.Popen(
                [dask, "worker", addr, "--nthreads", "1", "--no-nanny", "--no-dashboard"],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                env=env,
            )
            for _ in range(2)
        ]
        procs += workers
        with Client(addr, timeout="60s") as c:
            c.wait_for_workers(2, timeout=300)
        sc = scenario.load(pd_unc)
        killed = []

        def on_progress(done, total):
            if not killed and done < total:
                workers[0].send_signal(signal.SIGKILL)
                killed.append(done)

        res = robust.run(sc, 40, scheduler=addr, chunk=2, on_progress=on_progress)
        assert killed and killed[0] < 40
        assert workers[0].wait(timeout=60) == -signal.SIGKILL
        with Client(addr, timeout="60s") as c:
            assert len(c.scheduler_info(n_workers=-1)["workers"]) == 1
        ref = robust.run(sc, 40, workers=0)
        got = json.dumps(res.as_dict(engine=False), sort_keys=True)
        assert got == json.dumps(ref.as_dict(engine=False), sort_keys=True)
        assert res.engine["tasks"] == 20 and res.engine["workers"] == 2
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=60)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        if sched.stderr:
            sched.stderr.close()


# ----------------------------------------------------------------------------- timing margins
INTEGRATOR = """schema = 1
name = "integrator"
description = "P = 1/s (the rate of a free unit mass), C = K: u = -K v"
[plant]
model = "linear"
M = [[1.0]]
K = [[0.0]]
B = [1.0]
[sensor]
velocity = "exact"
[controller]
kind = "pd"
kp = 0.0
kd = {K}
tau = 0.0
[loop]
rate = {rate}
computation_delay = false
"""


@pytest.mark.parametrize("rate", [1000.0, 20000.0])
def test_jitter_and_delay_margin_of_an_integrator_loop(rate):
    """P = 1/s, C = K. Kao & Lincoln (2004): the continuous loop is stable for any time-varying
    delay below 1/K; its constant-delay margin is pi/(2K) (phase margin pi/2 at crossover K).
    Sampled with ZOH at Ts: G(z) = -K (1 - z^-1) z^-1 / (1 - (1 - K Ts) z^-1), peak 2K/(2 - K Ts)
    at Nyquist, Gram matrix Ts, so gamma^2 = 4 K^2 Ts / (2 - K Ts)^2 and the margin is the largest
    min(M Ts, 1/(M gamma^2)) over M (closed form, the tolerance is rounding)."""
    from tauctl.quantize import quantize
    from tauctl.timing import margins

    k = 10.0
    sc = scenario.loads(INTEGRATOR.format(K=k, rate=rate))
    m = margins(sc, quantize(sc), delay=rate < 5000.0)  # 0.157 s at 20 kHz: 3 140 more states
    ts = 1.0 / rate
    c = (2.0 - k * ts) ** 2 / (4.0 * k * k * ts)
    want = max(min(mm * ts, c / mm) for mm in range(1, 10 * int(rate)) if (mm - 1) * ts < c / mm)
    assert m.gamma == pytest.approx(math.sqrt(1.0 / c), rel=1e-9)
    assert m.jitter == pytest.approx(want, rel=1e-9)
    assert 1.0 / k - ts <= m.jitter < 1.0 / k  # -> 1/K as Ts -> 0
    if rate < 5000.0:
        # the constant-delay margin of the sampled loop: pi/(2K) less the ZOH's half period
        # (the bisection's tolerance is 1e-4 relative)
        assert m.delay == pytest.approx(math.pi / (2 * k) - ts / 2, abs=0.05 * ts)
        assert m.jitter < m.delay


def test_shipped_loop_stays_stable_with_jitter_below_its_margin():
    """The simulator with actuation jitter drawn up to 0.9 x the jitter margin: every seeded run
    settles (the full 1 000-run check of every shipped scenario is scripts/jitter_check.py,
    run by make bench); the jitter does change the response (slower settling)."""
    import dataclasses

    from tauctl import robust
    from tauctl.quantize import quantize
    from tauctl.simulate import simulate
    from tauctl.timing import margins

    sc = scenario.load(PD)
    cfg = quantize(sc)
    m = margins(sc, cfg)
    assert 0.0 < m.jitter < m.delay
    base = robust.settling_time(sc, simulate(sc, cfg))
    for seed in range(8):
        s2 = dataclasses.replace(sc, timing=scenario.Timing(act_jitter=0.9 * m.jitter, seed=seed))
        run = simulate(s2, cfg)
        ts = robust.settling_time(s2, run)
        assert run.status == "ok" and math.isfinite(ts) and ts > base


def test_margins_of_a_delay_line_beyond_the_dense_analysis_are_not_computed():
    """A 5000-sample delay line (the shipped long-delay PR scenario): the analysed loop is larger
    than timing.MAX_STATES, so both margins are nan with the reason, quickly, never attempted."""
    from tauctl.quantize import quantize
    from tauctl.timing import MAX_STATES, margins

    sc = scenario.load(PD.parent / "ochoa2019-pr-sigma-star-long-delay.toml")
    m = margins(sc, quantize(sc))
    assert math.isnan(m.jitter) and math.isnan(m.delay)
    assert f"beyond the dense analysis's {MAX_STATES}" in m.note
    d = m.as_dict()
    assert d["jitter_margin"] is None and d["delay_margin"] is None and d["note"] == m.note
