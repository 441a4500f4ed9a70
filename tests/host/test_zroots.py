"""tauctl.zroots: eigenvalues of long shift-register maps outside a circle, certified."""

import numpy as np
import pytest
import scipy.sparse
from numpy.testing import assert_allclose
from tauctl.zroots import reduce, roots_outside

TS = 1e-4  # [s]


def _recurrence(a, lines, n_extra=0):
    """P of x_{k+1} = a x_k + sum_j b_j x_{k - N_j} (one delay line of max N_j samples): state
    (x, line[0..N-1]) with line[i] = x_{k-1-i}; n_extra decoupled states x' = 0.5 x."""
    nmax = max(n for n, _ in lines)
    m = 1 + nmax + n_extra
    rows, cols, vals = [0], [0], [a]
    for n, b in lines:
        rows.append(0)
        cols.append(n)  # line[n-1] = x_{k-n}
        vals.append(b)
    rows.append(1)
    cols.append(0)
    vals.append(1.0)
    for i in range(2, nmax + 1):
        rows.append(i)
        cols.append(i - 1)
        vals.append(1.0)
    for j in range(n_extra):
        rows.append(1 + nmax + j)
        cols.append(1 + nmax + j)
        vals.append(0.5)
    return scipy.sparse.csr_array((vals, (rows, cols)), shape=(m, m))


def test_reduction_keeps_the_characteristic_polynomial():
    # det(zI - P) = z^K det T(z), checked against numpy's dense determinant at random points
    p = _recurrence(0.9, [(5, -0.3), (9, 0.2)], n_extra=2)
    red = reduce(p)
    assert red.copies == 9 and red.n == 3 and [d for d, _ in red.terms] == [0, 5, 9]
    rng = np.random.default_rng(3)
    dense = p.toarray()
    for z in rng.normal(size=4) + 1j * rng.normal(size=4):
        t = z * np.eye(red.n, dtype=complex)
        for d, c in red.terms:
            t -= c * z ** (-d)
        assert_allclose(
            z**red.copies * np.linalg.det(t),
            np.linalg.det(z * np.eye(p.shape[0]) - dense),
            rtol=1e-10,
        )


def test_all_roots_of_a_pure_delay_ring_are_found_and_certified():
    # x_{k+1} = b x_{k-N}: z^(N+1) = b, every root on |z| = b^(1/(N+1)) at the angles
    # 2 pi k/(N+1) (closed form); N = 4095 gives 4096 roots, all right of the line
    n, b = 4095, 0.5
    rho = b ** (1.0 / (n + 1))
    zr = roots_outside(_recurrence(0.0, [(n, b)]), TS, min_re=np.log(rho) / TS - 1.0)
    assert zr.ok and zr.count == zr.found == n + 1
    z = np.exp(np.array([r.s for r in zr.roots]) * TS)
    assert_allclose(np.abs(z), rho, rtol=1e-12)
    k = np.sort(np.mod(np.angle(z) * (n + 1) / (2 * np.pi), n + 1))
    assert_allclose(k, np.round(k), atol=1e-7)
    assert np.unique(np.round(k)).size == n + 1


@pytest.mark.parametrize(
    "a, lines",
    [
        (0.999, [(200, -0.002)]),  # one line, the roots of z^N (z - a) = b
        (0.998, [(91, -0.0011), (114, 0.0007)]),  # two lines: a second chain at 114 - 91
    ],
)
def test_recurrences_against_numpy_roots(a, lines):
    # reference: numpy.roots of the characteristic polynomial z^(N+1) - a z^N - sum b_j z^(N-N_j)
    nmax = max(n for n, _ in lines)
    coef = np.zeros(nmax + 2)
    coef[0], coef[1] = 1.0, -a
    for n, b in lines:
        coef[1 + n] -= b
    ref = np.roots(coef)
    line = -40.0  # [1/s]: |z| > exp(line Ts)
    ref = ref[np.abs(ref) > np.exp(line * TS)]
    zr = roots_outside(_recurrence(a, lines), TS, min_re=line)
    assert zr.ok and zr.count == ref.size
    got = np.exp(np.array([r.s for r in zr.roots]) * TS)
    for z in ref:
        assert np.min(np.abs(got - z)) <= 1e-10 * abs(z)


def test_count_mode_returns_the_rightmost_roots():
    zr = roots_outside(_recurrence(0.999, [(200, -0.002)]), TS, count=6)
    assert zr.ok and len(zr.roots) >= 6
    coef = np.zeros(202)
    coef[0], coef[1], coef[201] = 1.0, -0.999, 0.002
    ref = np.log(np.roots(coef).astype(complex)) / TS  # numpy.roots as the reference
    ref = ref[np.argsort(-ref.real)][:6]
    got = np.array([r.s for r in zr.roots[:6]])
    assert_allclose(np.sort_complex(got), np.sort_complex(ref), rtol=1e-10)
