"""tauctl.sampled: the exact one-period map of the sampled loop and its spectrum."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp
from scipy.signal import cont2discrete
from tauctl import budget
from tauctl.errors import BudgetError, ScenarioError
from tauctl.models import closed_loop, linear_plant
from tauctl.quantize import quantize
from tauctl.sampled import (
    firmware_loop,
    integer_delay,
    loop_spectrum,
    predict_loop,
    reference,
    sampled_loop,
    sampled_spectrum,
)
from tauctl.scenario import load, loads, with_controller_params
from tauctl.spectrum import rightmost_roots


def _osc(ctrl: str, rate: float = 100.0, extra: str = "", comp: bool = True):
    # m q'' + c q' + k q = u with m = 2 kg, c = 0.4 N s/m, k = 50 N/m
    return loads(
        'schema = 1\nname = "t"\n[plant]\nmodel = "linear"\nM = [[2.0]]\nC = [[0.4]]\n'
        f"K = [[50.0]]\nB = [1.0]\n[controller]\n{ctrl}\n[loop]\nrate = {rate}\n"
        f"computation_delay = {'true' if comp else 'false'}\n{extra}"
    )


def _design(sc, gains=None, delays=None, **kw):
    """Spectrum of the sampled model at explicit (default: design) gains and delays."""
    return loop_spectrum(sampled_loop(sc, gains, delays), **kw)


def _c2d(sc):
    pl = linear_plant(sc)
    ad, bd, *_ = cont2discrete((pl.A, pl.B, np.eye(2), np.zeros((2, 1))), 1.0 / sc.loop.rate)
    return ad, bd


def test_no_delay_loop_is_phi_plus_gamma_k():
    sc = _osc(
        'kind = "pd"\nkp = 30.0\nkd = 2.0\ntau = 0.0',
        comp=False,
        extra='[sensor]\nvelocity = "exact"\n',
    )
    ad, bd = _c2d(sc)  # scipy.signal.cont2discrete ZOH as the independent reference
    k = np.array([[-30.0, -2.0]])
    ev = np.sort_complex(np.linalg.eigvals(ad + bd @ k))
    sp = _design(sc)
    z = np.sort_complex(np.array(sp.z))
    assert_allclose(z, ev, rtol=1e-12)
    assert sp.size == 2 and sp.deadbeat == 0
    assert_allclose([r.value for r in sp.roots], np.log(np.array(sp.z)) * sc.loop.rate, rtol=1e-14)


def test_computation_delay_and_integer_delay_companion_form():
    # u_k = K x_{k-N}, applied one period later: X = (x_k, u_{k-1}, p_{k-1..k-N})
    sc = _osc(
        'kind = "pd"\nkp = 30.0\nkd = 2.0\ntau = 0.03', extra='[sensor]\nvelocity = "exact"\n'
    )
    ad, bd = _c2d(sc)
    nn = 3
    k = np.array([-30.0, -2.0])
    m = 2 + 1 + nn
    ref = np.zeros((m, m))
    ref[:2, :2] = ad
    ref[:2, 2] = bd[:, 0]  # the held command u_{k-1}
    ref[2, 2 + nn] = 1.0  # u_k = p_{k-N}, held during the next period
    ref[3, :2] = k  # p_k enters the line
    ref[4, 3] = 1.0
    ref[5, 4] = 1.0
    ev = np.sort_complex(np.linalg.eigvals(ref))
    sp = _design(sc)
    got = np.sort_complex(np.concatenate([np.array(sp.z), np.zeros(sp.deadbeat)]))
    assert_allclose(got, ev, atol=1e-13)


def test_fractional_actuation_and_sensing_delays_against_ode_integration():
    # Phi's plant block against solve_ivp of the continuous plant with the piecewise input.
    sc = _osc(
        'kind = "pd"\nkp = 30.0\nkd = 2.0\ntau = 0.02',
        rate=50.0,
        extra="[actuator]\ndelay = 0.0064\n[sensor]\ndelay = 0.0131\n",
    )
    loop = sampled_loop(sc)
    pl = linear_plant(sc)
    ts = 1.0 / 50.0

    # actuation offset D = Ts + 0.0064 s = 1.32 Ts: during period k the input is u_{k-2} on
    # [0, 0.32 Ts), u_{k-1} after. Propagate x and check the plant rows of Phi.
    def rhs(t, y, u):
        return pl.A @ y + pl.B[:, 0] * u

    lab = loop.labels
    i_u1, i_u2 = lab.index("u[k-1]"), lab.index("u[k-2]")
    for col, x0, u1, u2 in (
        (0, [1.0, 0.0], 0, 0),
        (i_u1, [0.0, 0.0], 1.0, 0),
        (i_u2, [0, 0], 0, 1.0),
    ):
        y = np.array(x0, float)
        y = solve_ivp(rhs, (0, 0.32 * ts), y, args=(u2,), rtol=1e-12, atol=1e-14).y[:, -1]
        y = solve_ivp(rhs, (0.32 * ts, ts), y, args=(u1,), rtol=1e-12, atol=1e-14).y[:, -1]
        assert_allclose(loop.Phi[:2, col], y, rtol=1e-9, atol=1e-12)
    # the sensing delay 0.0131 s = 0.655 Ts: the next sample is taken at 0.345 Ts into the period
    i_w = lab.index("w[0]")
    y = solve_ivp(rhs, (0, 0.32 * ts), [1.0, 0.0], args=(0.0,), rtol=1e-12, atol=1e-14).y[:, -1]
    y = solve_ivp(rhs, (0.32 * ts, 0.345 * ts), y, args=(0.0,), rtol=1e-12, atol=1e-14).y[:, -1]
    assert_allclose(loop.Phi[i_w, 0], y[0], rtol=1e-9)


def test_integer_delay_is_ceil_with_exact_multiples_kept():
    assert integer_delay(0.01, 1000.0) == 10
    assert integer_delay(0.0349217, 1000.0) == 35
    assert integer_delay(0.03, 100.0) == 3  # 0.03 * 100 = 3.0000000000000004
    assert integer_delay(0.0300001, 100.0) == 4
    assert integer_delay(0.0, 1000.0) == 0


def test_firmware_gains_and_delays_override():
    sc = _osc('kind = "pd"\nkp = 30.0\nkd = 2.0\ntau = 0.03')
    a = _design(sc, gains={"kp": 30.0 * (1 + 2**-20)}, delays={"tau": 4})
    b = _design(sc)
    assert sampled_loop(sc, delays={"tau": 4}).delays == {"tau": 4}
    assert a.size == b.size + 1
    with pytest.raises(ScenarioError, match="^gains.kr"):
        _design(sc, gains={"kr": 1.0})
    with pytest.raises(ScenarioError, match="^delays.tau"):
        _design(sc, delays={"tau": -1})


def test_sampled_spectrum_is_the_loop_of_the_firmware_configuration():
    # the firmware's loop: the quantized gains and integer delays of tauctl.quantize
    sc = _osc('kind = "pd"\nkp = 30.0\nkd = 2.0\ntau = 0.0349\n[actuator]\nlimit = 100.0')
    cfg = quantize(sc)
    a = sampled_spectrum(sc, cfg, count=6)
    b = _design(sc, cfg.physical_gains(), cfg.delay_samples(), count=6)
    assert cfg.delay_samples() == {"tau": 3}  # round(0.0349 * 100): the quantizer's rule
    assert_allclose([r.value for r in a.roots], [r.value for r in b.roots], rtol=0, atol=0)
    other = _osc('kind = "pd"\nkp = 30.0\nkd = 2.0\ntau = 0.0349', rate=200.0)
    with pytest.raises(ScenarioError, match="^cfg.rate_hz"):
        sampled_spectrum(other, cfg)


def test_bare_dde_has_no_sampled_model():
    sc = loads('schema = 1\nname = "d"\n[system]\nkind = "dde"\nA0 = [[0.0]]\n')
    with pytest.raises(ScenarioError, match="^system"):
        _design(sc)


def test_feed_forward_shift_registers_are_exact_zeros():
    # receptance with f = 0: the velocity path's line must not pollute the spectrum
    sc = _osc('kind = "receptance"\nf = [0.0]\ng = [-20.0]\ntau_f = 0.3\ntau_g = 0.02')
    sp = _design(sc)
    assert min(abs(z) for z in sp.z) > 1e-3
    assert sp.deadbeat >= 1


def _two_mass(rate: float, kp: float, kd: float):
    # szaksz-stepan-2021 dimensional: m1 = m2 = 1 kg, tau = 0.01 s, alpha = 0.5 -> k = 2500 N/m
    return loads(
        'schema = 1\nname = "t"\n[plant]\nmodel = "two_mass"\nk = 2500.0\n[controller]\n'
        f'kind = "pd"\nkp = {kp * 1e4}\nkd = {kd * 100.0}\ntau = 0.01\n[loop]\nrate = {rate}\n'
    )


@settings(max_examples=6, deadline=None)
@given(kp=st.floats(0.05, 0.35), kd=st.floats(0.6, 1.2))
def test_sampled_spectrum_tends_to_the_continuous_one(kp, kd):
    cont = rightmost_roots(closed_loop(_two_mass(1000.0, kp, kd)), count=4)
    for target in (r.value for r in cont.roots if r.im >= 0):
        errs = []
        for rate in (2000.0, 4000.0, 8000.0):
            sp = _design(_two_mass(rate, kp, kd), count=8)
            s = min((r.value for r in sp.roots), key=lambda v: abs(v - target))  # noqa: B023
            errs.append(abs(s - target))
        # first order in Ts: halving Ts at least roughly halves the error ...
        assert errs[1] < 0.7 * errs[0] and errs[2] < 0.7 * errs[1]
        # ... and stays below 3 W^2 Ts, W = 140 rad/s the fastest loop mode of this family
        assert errs[2] < 3.0 * 140.0**2 / 8000.0


def test_sampled_pid_tdf_matches_its_recursion():
    # Direct simulation of the recursion x_{k+1} = Phi x_k vs a hand-written firmware loop.
    sc = _osc(
        'kind = "pid_tdf"\nkp = 40.0\nki = 5.0\nkd = 3.0\nK0 = 10.0\nT = 0.05\nd_filter_hz = 20.0',
        rate=200.0,
    )
    loop = sampled_loop(sc)
    pl = linear_plant(sc)
    ts = 1 / 200.0
    ad, bd = _c2d(sc)
    beta = 1 - np.exp(-2 * np.pi * 20.0 * ts)
    x = np.array([0.01, 0.0])
    X = np.zeros(loop.Phi.shape[0])
    X[:2] = x
    # firmware-side state
    yprev, df, integ, hist, uprev = 0.0, 0.0, 0.0, [0.0] * 10, 0.0
    for _ in range(60):
        y = (pl.Cq @ x)[0]
        d = y - yprev
        df = df + beta * (d - df)
        u = -(40.0 + 10.0) * y - (3.0 / ts) * df + 10.0 * hist[-1] + integ
        integ -= 5.0 * ts * y
        hist = [y] + hist[:-1]
        yprev = y
        x = ad @ x + bd[:, 0] * uprev  # computation delay: last period's command
        uprev = u
        X = loop.Phi @ X
        assert_allclose(X[:2], x, rtol=1e-9, atol=1e-15)


# --------------------------------------------------------------------------- long delay lines
SCEN = Path(__file__).resolve().parents[2] / "scenarios"
SHIPPED_LOOPS = [
    p for p in sorted(SCEN.glob("*.toml")) if "dde" not in p.stem and "long-delay" not in p.stem
]


@pytest.mark.parametrize("path", SHIPPED_LOOPS, ids=lambda p: p.stem)
def test_structured_spectrum_equals_the_dense_one(path):
    # Every shipped loop, both methods: the same roots right of Re s = -120 (dense eigenvalues
    # of Phi as the reference; 1e-9 relative covers the dense solver's own error on the split
    # triple root of ochoa2019-pr-sigma-star, 4e-10 against a 40-digit Newton), the structured
    # count certified.
    sc = load(path)
    loop = firmware_loop(sc, quantize(sc))
    dense = loop_spectrum(loop, method="dense", min_re=-120.0)
    struct = loop_spectrum(loop, method="structured", min_re=-120.0)
    assert struct.method == "structured" and struct.certificate["ok"], struct.certificate
    assert struct.certificate["count"] == sum(r.multiplicity for r in dense.roots)
    got = np.array([r.value for r in struct.roots])
    for r in dense.roots:
        assert np.min(np.abs(got - r.value)) <= 1e-9 * max(abs(r.value), 1.0)  # s = 0 open loop


def test_a_long_delay_line_is_certified_where_the_dense_problem_is_refused():
    # ochoa2019-pr-sigma-star-long-delay: 5000 samples; the dense eigenproblem of the 5009-state
    # map (12 x 8 x 5009^2 bytes) exceeds the 2 GiB default budget and is refused up front,
    # naming the delay; the structured one is certified
    sc = load(SCEN / "ochoa2019-pr-sigma-star-long-delay.toml")
    cfg = quantize(sc)
    with pytest.raises(BudgetError, match=r"^controller\.tau: expected a dense 5009 x 5009 "):
        sampled_spectrum(sc, cfg, count=4, method="dense")
    sp = sampled_spectrum(sc, cfg, count=4)
    assert sp.method == "structured" and sp.certificate["ok"]
    assert sp.certificate["count"] == sp.certificate["found"] >= 4
    # The continuous design has a triple root at -sigma* = -1.993999 (Eqs. 57-59 time-scaled,
    # the scenario's provenance); sampling splits it by O((Ts/tau)^(1/3)) but its mean moves by
    # O(Ts/tau): the three sampled roots nearest -sigma* average to it within 3 %
    vals = np.array([r.value for r in sampled_spectrum(sc, cfg, min_re=-4.0).roots])
    near = vals[np.argsort(np.abs(vals + 1.993999))][:3]
    assert_allclose(np.mean(near).real, -1.993999, rtol=0.03)
    assert abs(np.mean(near).imag) < 1e-9


def test_predict_of_a_long_line_is_the_dense_recurrence():
    # predict_loop propagates the reduced recurrence (copies read from the history); the
    # reference is X_{k+1} = Phi X_k + Gamma rho_k + c with the dense Phi (numpy), 1e-12 of the
    # largest state
    sc = load(SCEN / "szaksz2021-pd-stable.toml")
    sc = with_controller_params(sc, {"tau": 0.06})  # 600 samples at 10 kHz
    loop = sampled_loop(sc)
    pr = predict_loop(sc, loop, duration=0.3)
    phi = loop.Phi
    x = loop.x0.copy()
    xs, us = [], []
    for k in range(pr.t.size):
        rho = reference(sc, k / sc.loop.rate)
        xs.append(x[: loop.n_plant].copy())
        us.append(loop.Cu @ x + loop.Du @ rho)
        x = phi @ x + loop.Gamma @ rho + loop.c
    xs = np.array(xs)
    assert_allclose(pr.x, xs, rtol=0, atol=1e-12 * np.max(np.abs(xs)))
    assert_allclose(pr.u, us, rtol=0, atol=1e-12 * np.max(np.abs(us)))


def test_a_prediction_too_long_for_the_budget_is_refused():
    sc = load(SCEN / "szaksz2021-pd-stable.toml")
    with budget.limit("1M"), pytest.raises(BudgetError, match=r"^sim\.duration: expected a "):
        predict_loop(sc, sampled_loop(sc), duration=100.0)


def _variants():
    """Loops no shipped scenario has: the plain PR law (Ochoa-Ortega et al. 2019 Eq. 42 on the
    measured state), an open loop, fractional sensing and actuation transport delays with exact
    velocities, a user (linear) plant with a 40-sample line."""
    import dataclasses as dc

    sig = load(SCEN / "ochoa2019-pr-sigma-star.toml")
    pr = {**sig.controller.params, "kp": 3.0, "kr": 1.0, "alpha1": 0.0, "alpha2": 0.0}
    pr["tau"] = 0.03  # 300 samples at 10 kHz
    yield "pr", dc.replace(sig, controller=dc.replace(sig.controller, kind="pr", params=pr))
    pd = load(SCEN / "szaksz2021-pd-stable.toml")
    yield "none", dc.replace(pd, controller=dc.replace(pd.controller, kind="none", params={}))
    yield (
        "transport",
        dc.replace(
            with_controller_params(pd, {"tau": 0.03}),
            sensor=dc.replace(pd.sensor, delay=1.5e-4, velocity="exact"),
            actuator=dc.replace(pd.actuator, delay=2.3e-4),
        ),
    )
    yield "linear", _osc('kind = "pd"\nkp = 30.0\nkd = 2.0\ntau = 0.4')


@pytest.mark.parametrize(
    "name, sc", list(_variants()), ids=lambda v: v if isinstance(v, str) else ""
)
def test_structured_spectrum_of_other_laws_and_delays(name, sc):
    # as test_structured_spectrum_equals_the_dense_one (dense eigenvalues of Phi as the
    # reference, 1e-9 relative), on the families and options the shipped loops do not cover
    loop = sampled_loop(sc)
    dense = loop_spectrum(loop, method="dense", min_re=-80.0)
    struct = loop_spectrum(loop, method="structured", min_re=-80.0)
    assert struct.certificate["ok"], struct.certificate
    assert struct.certificate["count"] == sum(r.multiplicity for r in dense.roots), name
    got = np.array([r.value for r in struct.roots])
    for r in dense.roots:
        assert np.min(np.abs(got - r.value)) <= 1e-9 * max(abs(r.value), 1.0)  # s = 0 open loop
