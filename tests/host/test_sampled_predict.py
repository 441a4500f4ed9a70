"""tauctl.sampled.predict: the sampled linear model's time response against the native
firmware-in-the-loop simulation (tauctl.simulate), in the linear regime.

Every comparison runs the shipped scenario with an ideal sensor (encoder_cpr 0, noise 0) and the
gains and integer delays the firmware really used (SimResult.firmware), so that what is left is
the firmware's fixed-point arithmetic (Q31 signals, the ideal sensor's one count per Q31 LSB of the
position full scale, the command's Q31 LSB) plus the plant's nonlinearity at the amplitude chosen;
the tolerances state the measured agreement and its source. Errors are per plant state, relative
to that state's largest |value| over the run (the response amplitude).
"""

from __future__ import annotations

import dataclasses as dc
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from tauctl import scenario as scn
from tauctl.sampled import firmware_values, linear_settling, predict, reference, sampled_loop
from tauctl.simulate import simulate

ROOT = Path(__file__).resolve().parents[2]


def _load(name: str):
    return scn.load(ROOT / "scenarios" / f"{name}.toml")


def _ideal(sc, *, scale: float = 1.0, duration: float | None = None, ref=None, ctrl=None, q0=None):
    """A copy with an ideal sensor, the reference amplitude and the initial offset scaled by
    `scale`, optional replacements of [reference] fields / [controller] params / [initial]."""
    sens = dc.replace(sc.sensor, encoder_cpr=0.0, noise_std=0.0)
    r = dc.replace(sc.reference, amplitude=sc.reference.amplitude * scale)
    if ref:
        r = dc.replace(r, **ref)
    ini = dc.replace(
        sc.initial,
        q=tuple(x * scale for x in sc.initial.q),
        qd=tuple(x * scale for x in sc.initial.qd),
    )
    if q0 is not None:
        ini = dc.replace(sc.initial, q=q0[0], qd=q0[1])
    out = dc.replace(sc, sensor=sens, reference=r, initial=ini)
    if ctrl:
        out = dc.replace(
            out, controller=dc.replace(sc.controller, params={**sc.controller.params, **ctrl})
        )
    if duration is not None:
        out = dc.replace(out, sim=dc.replace(sc.sim, duration=duration))
    return out


def _compare(sc):
    """(relative max error per state, simulation, prediction)."""
    res = simulate(sc)
    assert res.status == "ok"
    gains, delays = firmware_values(res.firmware)
    pr = predict(sc, gains, delays)
    n = pr.x.shape[1]
    xs = res.data[:, 1 : 1 + n]
    assert xs.shape == pr.x.shape
    assert_array_equal(pr.t, res.t)  # the same ticks t_k = k / rate
    assert_array_equal(pr.ref, res.col("ref"))  # sim_reference_eval mirrored bit for bit
    rel = np.abs(xs - pr.x).max(axis=0) / np.abs(xs).max(axis=0)
    return rel, res, pr


# ----------------------------------------------------------------------------- pd
def test_pd_clamp_step_agrees_with_simulation():
    # szaksz-stepan-2021 two-mass arm, delayed collocated PD (Sec. 3, kp 2000 N/m, kd 100 N s/m,
    # tau 100 samples at 10 kHz, computation delay), the shipped 0.01 m step. With the clamp
    # saturation (inactive: |F| <= 20 N << Q) and C = 0 the loop is linear; measured 4.3e-8
    # (velocity x1'), 6e-9 (positions): the force's Q31 LSB (Q / 2^31 ~ 1e-6 N) and the ideal
    # sensor's count = 1 Q31 LSB of the position full scale.
    sc = _ideal(_load("szaksz2021-pd-stable"), duration=1.0, ctrl={"saturation": "clamp"})
    rel, res, pr = _compare(sc)
    assert np.all(rel <= 1e-6), rel
    # the command too: the step's first command is -kp (0 - 0.01) = 20 N
    assert_allclose(pr.u, res.col("u_cmd"), rtol=0, atol=1e-5 * np.abs(pr.u).max())


def test_pd_tanh_small_step_agrees_with_simulation():
    # The shipped tanh saturation Q tanh(F/Q) at a 1 mm step: the cubic term (F/Q)^2/3 ~ 3e-7
    # and the force's LSB against the 2 N amplitude (5e-7) are what is left; measured 4.8e-7.
    sc = _ideal(_load("szaksz2021-pd-stable"), scale=0.1, duration=1.0)
    rel, _, _ = _compare(sc)
    assert np.all(rel <= 1e-6), rel


def test_pd_tanh_full_amplitude_shows_the_saturation():
    # At the shipped 0.01 m the tanh's cubic term (20/2000)^2/3 = 3.3e-5 shows: the prediction
    # is then linear-regime accurate to 1e-4, not 1e-6 (this test can fail both ways).
    sc = _ideal(_load("szaksz2021-pd-stable"), duration=1.0)
    rel, _, _ = _compare(sc)
    assert np.all(rel <= 1e-4), rel
    assert np.max(rel) > 1e-6, rel


# ----------------------------------------------------------------------------- pid_tdf
def test_pid_tdf_presliding_step_agrees_with_simulation():
    # gupta-wang-barry-2020 PID + TDF on the LuGre stage (Table 1, T = 216 samples at 10 kHz).
    # The shipped ramp starts far from the sliding operating point (z = 0, no integral: a
    # stick-slip start-up, see test_pid_tdf_ramp_*), so the transient is checked on the
    # presliding linearisation (V = 0: z' = X', F = sigma0 z + (sigma1 + sigma2) X') with a step.
    # Its nonlinearity sigma0 |z| / g is relative ~ sigma0 A / f_s = 3.4e-8 at A = 1e-13 m
    # (measured 2.1e-5 at 1e-9 m, 2.1e-7 at 1e-11 m: linear in A); measured 2.7e-8 (X),
    # 1.5e-7 (X').
    sc = _ideal(
        _load("gupta2020-pid-tdf-stable"),
        duration=1.0,
        ref={"kind": "step", "amplitude": 1e-13, "t0": 0.01},
        q0=((0.0,), (0.0,)),
    )
    rel, res, pr = _compare(sc)
    assert np.all(rel <= 1e-6), rel
    assert_allclose(pr.u, res.col("u_cmd"), rtol=0, atol=1e-5 * np.abs(pr.u).max())


def test_pid_tdf_ramp_reaches_the_predicted_slide():
    # The shipped ramp (v = 8.4315 mm/s): the model is linearised about the steady slide
    # x* = (V t, V, z_s), u* = g(V) + sigma2 V (Eqs. 16-19), carried as the constant input c.
    # The start-up (z = 0, integral 0) is a stick-slip transient the linear model does not follow
    # (the velocity reverses), but both settle on the same slide: over the last second the
    # position agrees to 1e-6 of its value and the bristle deflection to 1e-4 of z_s (the sim's
    # command moves in LSB steps of its actuator full scale).
    sc = _ideal(_load("gupta2020-pid-tdf-stable"), duration=4.0)
    res = simulate(sc)
    gains, delays = firmware_values(res.firmware)
    pr = predict(sc, gains, delays)
    last = pr.t >= 3.0
    xs = res.data[:, 1:4]
    assert_allclose(pr.x[last, 0], xs[last, 0], rtol=1e-6, atol=0)
    zs = pr.x[-1, 2]
    assert_allclose(pr.x[last, 2], xs[last, 2], rtol=0, atol=1e-4 * zs)
    # and the transient does differ: the linear model misses the stick-slip start
    assert np.abs(pr.x[:, 1] - xs[:, 1]).max() > 0.5 * sc.reference.velocity


# ----------------------------------------------------------------------------- API
def test_initial_state_and_reference_follow_the_simulator():
    sc = _ideal(_load("szaksz2021-pd-stable"), q0=((0.002, -0.001), (0.0, 0.0)))
    lp = sampled_loop(sc)
    # plant state from [initial]; the force delay line (100 samples) and the commands in flight
    # empty (0); the velocity estimator primed on the first sample
    assert_array_equal(lp.x0[:4], [0.002, 0.0, -0.001, 0.0])
    o, n = lp.blocks["qprev"]
    assert_array_equal(lp.x0[o : o + n], [0.002, -0.001])
    o, n = lp.blocks["p"]
    assert n == 100 and not np.any(lp.x0[o : o + n])
    # a step reference enters through Gamma: rho = (A, 0, 0, 0, 0) from t0 on
    assert_array_equal(reference(sc, 0.0999), [0.0] * 5)
    assert_array_equal(reference(sc, 0.1), [0.01, 0, 0, 0, 0])
    # and Phi (the spectrum's map) is unchanged by the reference input
    base = _load("szaksz2021-pd-stable")
    assert_array_equal(sampled_loop(base).Phi, lp.Phi)


def test_linear_settling_of_the_pd_step():
    sc = _ideal(_load("szaksz2021-pd-stable"), duration=3.0, ctrl={"saturation": "clamp"})
    st = linear_settling(sc)
    # settles onto the 0.01 m step (static gain 1: no spring to ground, PD on x1)
    assert_allclose(st["final"], 0.01, rtol=1e-3)
    assert st["t_start"] == pytest.approx(0.1)
    # rightmost pair -9.42 +- 131j (scenario notes): 2 % in about ln(50)/9.4 = 0.42 s
    assert 0.2 < st["t_settle"] < 0.8
    assert 0.0 < st["t_rise"] < st["t_settle"]
