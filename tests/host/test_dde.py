"""tauctl.dde: validation and the state-space / mechanical constructors."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from tauctl.dde import DDE, Feedback
from tauctl.errors import ModelError


def test_dde_stores_readonly_float_matrices():
    d = DDE([[0, 1], [-2, -3]], [(0.5, [[0, 0], [1, 0]])])
    assert d.n == 2
    assert d.A0.dtype == float and not d.A0.flags.writeable
    assert_allclose(d.taus, [0.5], rtol=0)
    assert d.tau_max == 0.5
    assert d.labels == ("x0", "x1")


@pytest.mark.parametrize(
    "a0, delays, field",
    [
        ([[1, 2, 3]], [], "A0"),
        ([[1, np.nan], [0, 1]], [], "A0"),
        ([[0.0]], [(-1.0, [[1.0]])], "delays[0].tau"),
        ([[0.0]], [(float("nan"), [[1.0]])], "delays[0].tau"),
        ([[0.0]], [(float("inf"), [[1.0]])], "delays[0].tau"),
        ([[0.0, 0.0], [0.0, 0.0]], [(1.0, [[1.0]])], "delays[0].A"),
        ([[0.0]], [(1.0, [[1.0]]), (2.0, [[np.inf]])], "delays[1].A"),
        ([[0.0]], [(1.0,)], "delays[0]"),
        ([[0.0]], [("x", [[1.0]])], "delays[0].tau"),
    ],
)
def test_dde_rejects_bad_input_naming_the_field(a0, delays, field):
    with pytest.raises(ModelError) as exc:
        DDE(a0, delays)
    assert str(exc.value).startswith(field + ":")


def test_char_matrix_and_derivative_match_finite_differences():
    rng = np.random.default_rng(3)
    a0, a1, a2 = rng.normal(size=(3, 3, 3))
    d = DDE(a0, [(0.3, a1), (1.1, a2)])
    s = 0.4 + 1.7j
    expect = s * np.eye(3) - a0 - a1 * np.exp(-0.3 * s) - a2 * np.exp(-1.1 * s)
    assert_allclose(d.char_matrix(s), expect, rtol=1e-15, atol=1e-15)
    h = 1e-6
    fd = (d.char_matrix(s + h) - d.char_matrix(s - h)) / (2 * h)
    # central difference, O(h^2) truncation
    assert_allclose(d.char_matrix_derivative(s), fd, rtol=0, atol=1e-8)


def test_merged_folds_zero_delays_and_sums_equal_delays():
    d = DDE([[1.0]], [(0.0, [[2.0]]), (0.5, [[3.0]]), (0.5, [[4.0]])]).merged()
    assert_allclose(d.A0, [[3.0]], rtol=0)
    assert len(d.delays) == 1 and d.delays[0][0] == 0.5
    assert_allclose(d.delays[0][1], [[7.0]], rtol=0)


def test_from_state_space_builds_b_times_k():
    a = [[0, 1], [0, 0]]
    b = [0, 1]
    d = DDE.from_state_space(a, b, [(0.2, [-3.0, -4.0])])
    assert_allclose(d.A0, a, rtol=0)
    assert_allclose(d.delays[0][1], [[0, 0], [-3, -4]], rtol=0)


def test_from_mechanical_single_dof_matches_hand_built_matrices():
    # m q'' + c q' + k q = u, u = -kp q(t - tau) - kd q'(t - tau)
    m, c, k, kp, kd, tau = 2.0, 0.3, 5.0, 7.0, 1.5, 0.1
    d = DDE.from_mechanical([[m]], [[c]], [[k]], [1.0], [Feedback(tau, [-kp], [-kd])])
    assert_allclose(d.A0, [[0, 1], [-k / m, -c / m]], rtol=1e-15)
    assert_allclose(d.delays[0][1], [[0, 0], [-kp / m, -kd / m]], rtol=1e-15)
    assert d.labels == ("q0", "q0'")


def test_from_mechanical_two_dof_with_tuple_feedback():
    mm = np.diag([1.0, 2.0])
    kk = np.array([[2.0, -1.0], [-1.0, 1.0]])
    d = DDE.from_mechanical(mm, np.zeros((2, 2)), kk, [1.0, 0.0], [(0.3, [-1.0, 0.0], None)])
    assert d.n == 4
    assert_allclose(d.A0[2:, :2], -np.linalg.solve(mm, kk), rtol=1e-15)
    assert_allclose(d.delays[0][1][2:, :2], [[-1.0, 0.0], [0.0, 0.0]], rtol=1e-15)


def test_from_mechanical_rejects_singular_mass_matrix():
    with pytest.raises(ModelError, match="^M: expected a nonsingular mass matrix"):
        DDE.from_mechanical([[1.0, 1.0], [1.0, 1.0]], np.zeros((2, 2)), np.eye(2), [1.0, 0.0])


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(C=np.zeros((3, 3))), "C"),
        (dict(K=[[1.0, np.nan], [0.0, 1.0]]), "K"),
        (dict(B=[1.0, 0.0, 0.0]), "B"),
        (dict(feedback=[(-0.1, [1.0, 0.0], None)]), "feedback[0].tau"),
        (dict(feedback=[(0.1, [1.0, 0.0, 3.0], None)]), "feedback[0].Kq"),
        (dict(feedback=[(0.1, None, [[1.0, 2.0], [3.0, 4.0]])]), "feedback[0].Kv"),
    ],
)
def test_from_mechanical_rejects_mismatched_sizes(kwargs, field):
    args = dict(M=np.eye(2), C=np.zeros((2, 2)), K=np.eye(2), B=[1.0, 0.0], feedback=())
    args.update(kwargs)
    with pytest.raises(ModelError) as exc:
        DDE.from_mechanical(**args)
    assert str(exc.value).startswith(field + ":")
