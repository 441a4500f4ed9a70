"""tauctl.scenario: loader and validator; the shipped scenarios; the ``tauctl spectrum`` CLI."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose
from tauctl.cli import main
from tauctl.errors import ScenarioError
from tauctl.scenario import PLANT_DEFAULTS, load, loads

ROOT = Path(__file__).resolve().parents[2]
SCEN = ROOT / "scenarios"

BASE = """schema = 1
name = "t"
[plant]
model = "two_mass"
[controller]
kind = "pd"
kp = 2000.0
kd = 100.0
tau = 0.01
[loop]
rate = 1000.0
"""


def _with(old: str, new: str) -> str:
    assert old in BASE
    return BASE.replace(old, new)


def test_minimal_scenario_fills_the_documented_defaults():
    sc = loads(BASE)
    assert sc.kind == "closed_loop"
    assert dict(sc.plant.params) == dict(PLANT_DEFAULTS["two_mass"])
    assert sc.controller["saturation"] == "tanh" and sc.controller["Q"] == 0.0
    assert sc.controller["channel"] == 0
    assert sc.loop.computation_delay is True
    assert sc.sensor.velocity == "difference" and sc.sensor.velocity_beta == 1.0
    assert sc.reference.kind == "step"
    assert sc.initial.q == (0.0, 0.0)
    assert (sc.sim.duration, sc.sim.substeps, sc.sim.bound) == (5.0, 10, 1e3)
    with pytest.raises(AttributeError):
        sc.name = "x"  # frozen


@pytest.mark.parametrize(
    "text, message",
    [
        (_with("tau = 0.01", "tau = -1"), "controller.tau: expected a finite number >= 0, got -1"),
        (
            _with("tau = 0.01", "tau = nan"),
            "controller.tau: expected a finite number >= 0, got nan",
        ),
        (
            _with("tau = 0.01", 'tau = "x"'),
            'controller.tau: expected a finite number >= 0, got "x"',
        ),
        (_with("tau = 0.01\n", ""), "controller.tau: expected a finite number >= 0 (required)"),
        (_with("rate = 1000.0", "rate = 0.0"), "loop.rate: expected a finite number > 0, got 0.0"),
        (
            _with('model = "two_mass"', 'model = "three_mass"'),
            'plant.model: expected one of "two_mass", "flexible_joint", "motion_stage", '
            '"two_link_arm", "linear", got "three_mass"',
        ),
        (
            _with('model = "two_mass"', 'model = "two_mass"\nm1 = 0.0'),
            "plant.m1: expected a finite number > 0, got 0.0",
        ),
        (
            _with('model = "two_mass"', 'model = "two_mass"\nmass = 1.0'),
            "plant.mass: expected a known two_mass parameter field (C, k, m1, m2, model)",
        ),
        (_with('kind = "pd"', 'kind = "pdd"'), "controller.kind: expected one of"),
        (_with("schema = 1", "schema = 2"), "schema: expected an integer >= 1 and <= 1, got 2"),
        (_with('name = "t"', 'name = "Bad Name"'), "name: expected a name of [a-z0-9_-]"),
        (BASE + "[initial]\nq = [0.0]\n", "initial.q: expected an array of 2 finite numbers"),
        (BASE + '[sensor]\nvelocity = "magic"\n', "sensor.velocity: expected one of"),
        (BASE + "[sensor]\nvelocity_beta = 0.0\n", "sensor.velocity_beta: expected a finite"),
        (BASE + "[loop2]\n", "loop2: expected a known top-level field"),
        ("schema = 1\nname = 't'\n[plant\n", "scenario: expected valid TOML"),
    ],
)
def test_errors_name_the_field_and_what_was_expected(text, message):
    with pytest.raises(ScenarioError) as exc:
        loads(text)
    assert str(exc.value).startswith(message), str(exc.value)


def test_linear_plant_validation():
    good = (
        'schema = 1\nname = "l"\n[plant]\nmodel = "linear"\nM = [[1.0, 0.0], [0.0, 2.0]]\n'
        "K = [[2.0, -1.0], [-1.0, 1.0]]\nB = [1.0, 0.0]\nmeasured = 1\n"
        '[controller]\nkind = "pd"\nkp = 1.0\nkd = 0.1\ntau = 0.0\n[loop]\nrate = 100.0\n'
    )
    sc = loads(good)
    assert sc.plant["C"] == ((0.0, 0.0), (0.0, 0.0)) and sc.controller["channel"] == 1
    bad = good.replace("M = [[1.0, 0.0], [0.0, 2.0]]", "M = [[1.0, 1.0], [1.0, 1.0]]")
    with pytest.raises(ScenarioError, match=r"^plant.M: expected a nonsingular mass matrix"):
        loads(bad)
    bad = good.replace("K = [[2.0, -1.0], [-1.0, 1.0]]", "K = [[2.0, -1.0, 0.0], [-1.0, 1.0]]")
    with pytest.raises(ScenarioError, match=r"^plant.K\[0\]: expected a row of 2"):
        loads(bad)
    bad = good.replace("B = [1.0, 0.0]", "B = [1.0]")
    with pytest.raises(ScenarioError, match=r"^plant.B: expected an array of 2"):
        loads(bad)
    bad = good.replace("measured = 1", "measured = 2")
    with pytest.raises(ScenarioError, match=r"^plant.measured: expected an integer >= 0 and <= 1"):
        loads(bad)


def test_bare_dde_form():
    sc = loads(
        'schema = 1\nname = "d"\n[system]\nkind = "dde"\nA0 = [[0.0, 1.0], [-1.0, 0.0]]\n'
        "[[system.delay]]\ntau = 0.5\nA = [[0.0, 0.0], [-0.2, 0.0]]\n"
    )
    assert sc.kind == "dde" and sc.plant is None
    d = sc.system.to_dde()
    assert d.n == 2 and d.taus.tolist() == [0.5]
    with pytest.raises(ScenarioError, match=r"^system.delay\[0\].tau: expected a finite number"):
        loads(
            'schema = 1\nname = "d"\n[system]\nkind = "dde"\nA0 = [[0.0]]\n'
            "[[system.delay]]\ntau = -0.5\nA = [[1.0]]\n"
        )
    with pytest.raises(ScenarioError, match=r"^system.delay\[0\].A: expected a 1x1 matrix"):
        loads(
            'schema = 1\nname = "d"\n[system]\nkind = "dde"\nA0 = [[0.0]]\n'
            "[[system.delay]]\ntau = 0.5\nA = [[1.0, 2.0], [3.0, 4.0]]\n"
        )


def test_bare_dde_needs_only_the_system_table(tmp_path):
    # The minimal file: [system] and its delays; schema and name come from the defaults.
    f = tmp_path / "scalar-lambert.toml"
    f.write_text("[system]\nA0 = [[0.0]]\n[[system.delay]]\ntau = 1.0\nA = [[-1.0]]\n")
    sc = load(f)
    assert (sc.kind, sc.schema, sc.name) == ("dde", 1, "scalar-lambert")
    assert sc.system.to_dde().taus.tolist() == [1.0]
    # an explicit name and schema are kept and checked
    sc = load_text_at(tmp_path / "other.toml", 'schema = 1\nname = "given"\n' + BARE)
    assert sc.name == "given"
    with pytest.raises(ScenarioError, match=r"^schema: expected an integer >= 1 and <= 1, got 2"):
        load_text_at(tmp_path / "v2.toml", "schema = 2\n" + BARE)
    # no file to take a stem from: the name is required
    with pytest.raises(ScenarioError, match=r"^name: expected a string \(required\)"):
        loads(BARE)
    # a stem that is not a valid name is refused, naming the field and the default's origin
    with pytest.raises(ScenarioError, match=r"^name: expected a name of \[a-z0-9_-\] .*stem"):
        load_text_at(tmp_path / "Bad Stem.toml", BARE)
    # closed-loop scenarios keep both fields required
    with pytest.raises(ScenarioError, match=r"^schema: expected an integer .*\(required\)"):
        loads(BASE.replace("schema = 1\n", ""))


BARE = "[system]\nA0 = [[-1.0]]\n"


def load_text_at(path, text):
    path.write_text(text)
    return load(path)


def test_minimal_bare_dde_file_through_the_cli(tmp_path, capsys):
    # x' = -x(t - 1): the first Lambert W pair W_0(-1) = -0.318131505205 +- 1.337235701431i
    # (scipy.special.lambertw(-1, 0); tolerance 1e-10 on the printed JSON)
    f = tmp_path / "lambert.toml"
    f.write_text("[system]\nA0 = [[0.0]]\n[[system.delay]]\ntau = 1.0\nA = [[-1.0]]\n")
    assert main(["spectrum", str(f), "--json", "--count", "2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["scenario"] == "lambert" and out["certificate"]["ok"]
    top = [out["roots"][0]["re"], out["roots"][0]["im"]]
    assert_allclose(top, [-0.318131505205, 1.337235701431], atol=1e-10)


def test_receptance_and_fblin_checks():
    txt = BASE.replace('model = "two_mass"', 'model = "two_link_arm"').replace(
        'kind = "pd"\nkp = 2000.0\nkd = 100.0\ntau = 0.01',
        'kind = "receptance"\nf = [0.1]\ng = [0.0, 0.1]\ntau_f = 0.04\ntau_g = 0.05',
    )
    with pytest.raises(ScenarioError, match=r"^controller.f: expected an array of 2"):
        loads(txt)
    txt = BASE.replace(
        'kind = "pd"\nkp = 2000.0\nkd = 100.0\ntau = 0.01',
        'kind = "fblin_fs"\nbeta = [1.0, 2.0, 3.0, 4.0]',
    )
    with pytest.raises(ScenarioError, match=r"^controller.kind: expected a plant with a feedback"):
        loads(txt)


def test_missing_file_is_a_scenario_error(tmp_path):
    with pytest.raises(ScenarioError, match="expected a readable scenario file"):
        load(tmp_path / "nope.toml")


# --------------------------------------------------------------------------- shipped scenarios
SHIPPED = sorted(SCEN.glob("*.toml"))


def test_shipped_scenarios_cover_the_four_papers():
    names = {p.stem for p in SHIPPED}
    for need in (
        "szaksz2021-pd-stable",
        "szaksz2021-pd-hopf",
        "ochoa2019-pr-sigma-star",
        "ochoa2019-pr-table1-sigma2",
        "ochoa2019-pr-table1-sigma6",
        "ochoa2019-pr-table1-sigma12",
        "ochoa2019-fs",
        "gupta2020-pid-tdf-stable",
        "gupta2020-pid-tdf-unstable",
        "araujo2021-tc1-k",
        "araujo2021-tc1-k0",
        "araujo2021-tc2-k",
        "araujo2021-tc2-k0",
        "dde-lambert",
    ):
        assert need in names


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_shipped_scenario_loads_with_provenance(path):
    sc = load(path)
    assert sc.name == path.stem
    assert sc.provenance is not None and sc.provenance.where


# (scenario, stable?) as the papers state; continuous model
EXPECT_STABLE = {
    "szaksz2021-pd-stable": True,
    "szaksz2021-pd-hopf": False,
    "ochoa2019-pr-sigma-star": True,
    "ochoa2019-pr-table1-sigma2": True,
    "ochoa2019-pr-table1-sigma6": True,
    "ochoa2019-pr-table1-sigma12": True,
    "ochoa2019-fs": True,
    "gupta2020-pid-tdf-stable": True,
    "gupta2020-pid-tdf-unstable": False,
    "araujo2021-tc1-k": True,
    "araujo2021-tc1-k0": True,
    "araujo2021-tc2-k": True,
    "araujo2021-tc2-k0": False,
    "dde-lambert": True,
    "ochoa2019-pr-sigma-star-long-delay": True,  # Eqs. (57)-(59) time-scaled: -sigma* = -1.994
}


def test_shipped_scenarios_stability_both_models(capsys):
    for name, stable in EXPECT_STABLE.items():
        assert main(["spectrum", str(SCEN / f"{name}.toml"), "--json", "--count", "2"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["certificate"]["ok"], name
        assert (out["roots"][0]["re"] < 0) == stable, name
        if name == "dde-lambert":
            continue
        assert (
            main(
                [
                    "spectrum",
                    str(SCEN / f"{name}.toml"),
                    "--json",
                    "--model",
                    "sampled",
                    "--count",
                    "2",
                ]
            )
            == 0
        )
        out = json.loads(capsys.readouterr().out)
        # the firmware loop at the scenario's rate agrees on stability
        assert (out["roots"][0]["re"] < 0) == stable, name


def test_cli_json_contract_and_sigma_levels(capsys):
    assert (
        main(["spectrum", str(SCEN / "ochoa2019-pr-sigma-star.toml"), "--json", "--count", "5"])
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    r0 = out["roots"][0]
    assert set(r0) >= {"re", "im", "multiplicity", "residual"}
    assert r0["multiplicity"] == 3
    # ochoa-ortega-2019: sigma* = 28.549535 (Eq. 57)
    assert_allclose(r0["re"], -28.549535, atol=5e-7)
    re = [r["re"] for r in out["roots"]]
    assert re == sorted(re, reverse=True)
    # Table 1 points: the rightmost real part is the boundary's -sigma (printed tau's rounding)
    for sig, tol in ((2, 1e-3), (6, 3e-3), (12, 0.06)):
        assert (
            main(
                [
                    "spectrum",
                    str(SCEN / f"ochoa2019-pr-table1-sigma{sig}.toml"),
                    "--json",
                    "--count",
                    "1",
                ]
            )
            == 0
        )
        out = json.loads(capsys.readouterr().out)
        assert_allclose(out["roots"][0]["re"], -sig, atol=tol)


def test_cli_min_re_lambert(capsys):
    assert main(["spectrum", str(SCEN / "dde-lambert.toml"), "--json", "--min-re", "-2.5"]) == 0
    out = json.loads(capsys.readouterr().out)
    got = np.array([r["re"] + 1j * r["im"] for r in out["roots"]])
    assert_allclose(
        got,
        [
            -0.318131505205 + 1.337235701431j,
            -0.318131505205 - 1.337235701431j,
            -2.062277729598 + 7.588631178473j,
            -2.062277729598 - 7.588631178473j,
        ],
        atol=1e-12,
    )  # Lambert W: W_0(-1)
    assert out["certificate"]["count"] == 4


def test_cli_bad_input_exits_2_with_error_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(_with("tau = 0.01", "tau = -1"))
    proc = subprocess.run(
        [sys.executable, "-m", "tauctl", "spectrum", str(bad), "--json"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip() == "error: controller.tau: expected a finite number >= 0, got -1"
    assert proc.stdout == ""
    dde = SCEN / "dde-lambert.toml"
    proc = subprocess.run(
        [sys.executable, "-m", "tauctl", "spectrum", str(dde), "--model", "sampled"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 2 and proc.stderr.startswith("error: system:")
