"""Verification report: roots matched row by row, the fit's constant mode labelled as such,
response windows sized to the judged experiment."""

import numpy as np
from tauctl import verify
from tauctl.verify_report import _window, match_roots


def _verdict() -> verify.ScenarioVerdict:
    # the spectrum shape of araujo2021-tc1-k0 (verify's own numbers for that scenario): a real
    # dominant root and two pairs; identification also returns a fit mode at -2.334 that is no
    # sampled root, and (as in ochoa2019-pr-sigma-star) the constant mode near s = 0
    v = verify.ScenarioVerdict("shape", "")
    v.continuous = [-2.0885 + 0j, -2.4669 + 36.168j, -2.4669 - 36.168j, -4.96 + 38.22j]
    v.continuous_mult = [1, 1, 1, 1]
    v.sampled = [-2.0806 + 0j, -2.8787 + 34.77j, -2.8787 - 34.77j, -3.421 + 38.62j]
    v.equivalent = [-2.0806 + 0j, -2.9131 + 34.759j, -3.3807 + 38.624j]
    v.identified = [5.6e-4 + 0j, -2.0806 + 0j, -2.334 + 0j, -2.8787 - 34.77j, -2.8787 + 34.77j]
    return v


def test_identified_roots_are_matched_to_sampled_rows_and_the_rest_listed_apart():
    rows, apart = match_roots(_verdict())
    # one row per sampled root in the upper half-plane, in the sampled order
    assert [r.sampled for r in rows] == [-2.0806 + 0j, -2.8787 + 34.77j, -3.421 + 38.62j]
    assert [r.identified for r in rows] == [-2.0806 + 0j, -2.8787 + 34.77j, None]
    # continuous matched by nearness, not by sort position: -2.467+36.17j goes with the
    # -2.879+34.77j row, -4.96+38.22j with -3.421+38.62j
    assert [r.continuous for r in rows] == [-2.0885 + 0j, -2.4669 + 36.168j, -4.96 + 38.22j]
    kinds = {(k, z): why for k, z, why in apart}
    assert kinds[("identified", 5.6e-4 + 0j)].startswith("constant/drift mode")
    assert "no sampled root" in kinds[("identified", -2.334 + 0j)]
    assert len(apart) == 2


def test_response_window_follows_the_judged_experiment():
    t = np.linspace(0.0, 10.0, 10001)
    # the step on the slide at t0 = 5 s settling in 0.83 s: 2.5 settling times after it
    lo, hi = _window({"t0": 5.0, "ts_s": 0.8304, "ts_p": 0.8318}, t)
    assert abs(hi - (5.0 + 2.5 * 0.8318)) < 1e-12 and 4.8 < lo < 5.0
    # the motion stage's start-up transient: 0-1.6 s of a 10 s run, not the whole run
    lo, hi = _window({"t0": 0.0, "ts_s": 0.351, "ts_p": 0.657}, t)
    assert lo == 0.0 and abs(hi - 2.5 * 0.657) < 1e-12
