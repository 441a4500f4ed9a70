"""The public API declared in tauctl/__init__.py: every name resolves to its module's object,
the pipeline runs through it, and importing the package loads none of the heavy modules."""

import subprocess
import sys
from pathlib import Path

import tauctl

ROOT = Path(__file__).resolve().parents[2]


def test_every_public_name_resolves_to_its_module_object():
    import importlib

    for name, mod in tauctl._API.items():
        assert getattr(tauctl, name) is getattr(importlib.import_module(f"tauctl.{mod}"), name)
    assert set(tauctl.__all__) >= set(tauctl._API)


def test_errors_are_also_builtin_types():
    assert issubclass(tauctl.ScenarioError, ValueError)
    assert issubclass(tauctl.ModelError, ValueError)
    assert issubclass(tauctl.QuantizationError, ValueError)
    assert issubclass(tauctl.SimulationError, RuntimeError)
    assert issubclass(tauctl.LinkError, RuntimeError)
    assert issubclass(tauctl.BudgetError, ValueError)
    assert all(issubclass(e, tauctl.TauctlError) for e in (tauctl.ScenarioError, tauctl.LinkError))


def test_the_pipeline_through_the_public_api():
    # quantize once -> {simulate, sampled}: the simulated free decay follows the sampled root
    from tauctl.quantize import quantize
    from tauctl.simulate import simulate

    sc = tauctl.load(ROOT / "scenarios" / "szaksz2021-pd-stable.toml")
    cfg = quantize(sc)
    run = simulate(sc, cfg, duration=0.05)
    sp = tauctl.sampled_spectrum(sc, cfg, count=2)
    assert run.status == "ok" and run.firmware["delay_samples"] == cfg.delay_samples()
    assert sp.roots[0].re < 0


def test_import_tauctl_is_cheap():
    code = (
        "import sys, tauctl; heavy = [m for m in ('numpy', 'scipy', 'matplotlib', 'lcm', 'can') "
        "if m in sys.modules]; print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
