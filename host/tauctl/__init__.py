"""tauctl: delay-aware controllers from the paper to the motor driver.

The public API, in the order data flows through it (docs/architecture.md)::

    import tauctl
    from tauctl.quantize import quantize
    from tauctl.simulate import simulate

    sc  = tauctl.load("scenarios/szaksz2021-pd-stable.toml")     # scenario
    cfg = quantize(sc)                                           # firmware configuration, once
    run = simulate(sc, cfg)                                      # native firmware + C plant
    sp  = tauctl.sampled_spectrum(sc, cfg)                       # the firmware's sampled loop
    dde = tauctl.rightmost_roots(tauctl.closed_loop(sc))         # the continuous DDE
    v   = tauctl.verify_scenario(sc)                             # all of it, judged

Each name of ``__all__`` is importable from ``tauctl``; modules load on first use, so
``import tauctl`` stays cheap. ``quantize`` and ``simulate`` are both a module and its main
function, so the functions are imported from their modules (a package attribute cannot be both).
Everything else is reached through its module (``tauctl.charts``, ``tauctl.hopf``,
``tauctl.receptance``, ``tauctl.tune_pr``, ``tauctl.lcm_link``, ``tauctl.can_link``, ...).
"""

from __future__ import annotations

import importlib

from .errors import (
    BudgetError,
    LinkError,
    ModelError,
    QuantizationError,
    ScenarioError,
    SimulationError,
    TauctlError,
)

__version__ = "0.1.0"

#: public name -> module that defines it
_API = {
    "Scenario": "scenario",
    "load": "scenario",
    "loads": "scenario",
    "with_controller_params": "scenario",
    "with_rate": "scenario",
    "Ranges": "quantize",
    "FirmwareConfig": "quantize",
    "c_header": "cheader",
    "spectrum_shift": "sensitivity",
    "SimResult": "simulate",
    "build_job": "simulate",
    "SampledSpectrum": "sampled",
    "sampled_spectrum": "sampled",
    "predict": "sampled",
    "linear_settling": "sampled",
    "DDE": "dde",
    "closed_loop": "models",
    "linear_plant": "models",
    "Spectrum": "spectrum",
    "rightmost_roots": "spectrum",
    "ScenarioVerdict": "verify",
    "verify_scenario": "verify",
}

__all__ = [
    "__version__",
    "TauctlError",
    "ScenarioError",
    "ModelError",
    "QuantizationError",
    "SimulationError",
    "LinkError",
    "BudgetError",
    *_API,
]


def __getattr__(name: str) -> object:
    mod = _API.get(name)
    if mod is None:
        raise AttributeError(f"module 'tauctl' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{mod}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
