"""Identification: matrix pencil, settling and rise time, against closed-form references."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import signal
from tauctl import identify
from tauctl.errors import ModelError


def test_matrix_pencil_recovers_damped_modes_exactly():
    # Reference: the roots used to synthesise the data (noise-free, so exact to round-off).
    roots = np.array([-0.5 + 7.0j, -0.5 - 7.0j, -3.0 + 40.0j, -3.0 - 40.0j, -1.2])
    amps = np.array([1.0 + 0.3j, 1.0 - 0.3j, 0.2j, -0.2j, 0.7])
    t = np.arange(0, 4.0, 1e-3)
    y = np.real(np.exp(np.outer(t, roots)) @ amps)
    got = identify.dominant_roots(t, y, order=5, stride=5)
    assert_allclose(
        np.sort_complex([r.s for r in got]), np.sort_complex(roots), rtol=1e-8, atol=1e-8
    )


def test_matrix_pencil_uses_all_channels_to_see_a_mode_hidden_in_one():
    t = np.arange(0, 3.0, 2e-3)
    y1 = np.exp(-t) * np.cos(5 * t)  # only mode A
    y2 = np.exp(-2 * t) * np.sin(11 * t)  # only mode B
    got = identify.dominant_roots(t, np.column_stack([y1, y2]), order=4)
    assert_allclose(
        np.sort_complex([r.s for r in got]),
        np.sort_complex([-1 + 5j, -1 - 5j, -2 + 11j, -2 - 11j]),
        atol=1e-8,
    )


def test_identified_roots_are_sorted_rightmost_first_and_weak_ones_dropped():
    t = np.arange(0, 2.0, 1e-3)
    y = np.exp(-4 * t) + 1e-9 * np.exp(-0.1 * t)
    got = identify.dominant_roots(t, y, order=2, min_amplitude=1e-3)
    assert len(got) == 1
    assert_allclose(got[0].s, -4.0, atol=1e-6)


def test_matrix_pencil_tolerates_small_noise():
    rng = np.random.default_rng(1)
    t = np.arange(0, 5.0, 5e-3)
    y = np.exp(-0.8 * t) * np.cos(6 * t) + 1e-4 * rng.standard_normal(t.size)
    got = identify.dominant_roots(t, y, order=2)
    # With 1e-4 white noise on a unit response the pencil bias is far below 0.1 %.
    assert_allclose(
        np.sort_complex([r.s for r in got]), np.sort_complex([-0.8 - 6j, -0.8 + 6j]), rtol=1e-3
    )


def test_settling_and_rise_time_of_second_order_step_match_dense_reference():
    wn, zeta = 10.0, 0.3
    sys = signal.TransferFunction([wn**2], [1, 2 * zeta * wn, wn**2])
    t = np.linspace(0, 5, 50001)
    _, y = signal.step(sys, T=t)
    # Independent reference: the envelope bound e^{-zeta wn t}/sqrt(1-zeta^2) = 0.02 gives the
    # classic estimate; the exact 2 % time is the last band exit found on a 10x denser grid.
    td = np.linspace(0, 5, 500001)
    _, yd = signal.step(sys, T=td)
    exact = td[np.nonzero(np.abs(yd - 1.0) > 0.02)[0][-1]]
    ts = identify.settling_time(t, y, final=1.0, initial=0.0)
    assert abs(ts - exact) < 2e-4
    # The envelope e^{-zeta wn t}/sqrt(1 - zeta^2) bounds |y - 1|, so it bounds the settling time.
    assert ts <= np.log(1 / (0.02 * np.sqrt(1 - zeta**2))) / (zeta * wn)
    tr = identify.rise_time(t, y, final=1.0, initial=0.0)
    # Reference: crossing times of 0.1 and 0.9 on the dense grid.
    exact_tr = td[np.argmax(yd >= 0.9)] - td[np.argmax(yd >= 0.1)]
    assert abs(tr - exact_tr) < 2e-4


def test_settling_time_is_inf_when_never_settling_and_zero_when_always_inside():
    t = np.linspace(0, 1, 101)
    assert identify.settling_time(t, np.sin(40 * t) + t, final=1.0, initial=0.0) == np.inf
    y = 1.0 + 0.001 * np.exp(-t)
    assert identify.settling_time(t, y, final=1.0, initial=0.0) == 0.0


def test_identify_rejects_bad_input_with_clear_errors():
    t = np.linspace(0, 1, 100)
    with pytest.raises(ModelError, match="NaN"):
        identify.dominant_roots(t, np.full(100, np.nan), order=2)
    with pytest.raises(ModelError, match="uniformly"):
        identify.dominant_roots(t**2, np.ones(100), order=2)
    with pytest.raises(ModelError, match="order"):
        identify.dominant_roots(t, np.ones(100), order=90)
    with pytest.raises(ModelError, match="band"):
        identify.settling_time(t, t, band=2.0)
    with pytest.raises(ModelError, match="same"):
        identify.dominant_roots(t, np.ones(99), order=2)


def test_match_roots_pairs_nearest_once():
    pairs = identify.match_roots([1 + 1j, 1 - 1j, -5], [-5.1, 1.01 - 1j, 0.99 + 1j])
    assert pairs == [(1 + 1j, 0.99 + 1j), (1 - 1j, 1.01 - 1j), (-5, -5.1)]
    assert identify.match_roots([1.0], []) == [(1.0, None)]
