"""tauctl.spectrum: rightmost roots, clusters, and the argument-principle certificate."""

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.special import lambertw
from tauctl.dde import DDE, Feedback
from tauctl.errors import ModelError
from tauctl.spectrum import (
    count_roots_in_disk,
    count_roots_in_rectangle,
    ig_eigenvalues,
    rightmost_roots,
    root_bound,
)

# x'(t) = -x(t - 1): roots s = W_k(-1) (Lambert W), 12 decimals.
LAMBERT = [
    -0.318131505205 + 1.337235701431j,
    -0.318131505205 - 1.337235701431j,
    -2.062277729598 + 7.588631178473j,
    -2.062277729598 - 7.588631178473j,
]


def _scalar():
    return DDE([[0.0]], [(1.0, [[-1.0]])])


def test_lambert_w_roots_to_1e12():
    sp = rightmost_roots(_scalar(), min_re=-2.5)
    got = np.array([r.value for r in sp.roots])
    # W_k(-1), k = 0, 1 (12 decimals; scipy.special.lambertw agrees to 2.5e-16)
    assert_allclose(got, LAMBERT, rtol=0, atol=1e-12)
    # independent reference: scipy.special.lambertw, branches 0, -1, 1, -2
    ref = np.array([lambertw(-1.0, k) for k in (0, -1, 1, -2)])
    assert_allclose(got, ref, rtol=0, atol=1e-13)
    assert all(r.multiplicity == 1 and r.confirmed for r in sp.roots)
    assert max(r.backward_error for r in sp.roots) < 1e-14
    assert sp.certificate.ok and sp.certificate.count == 4


def test_more_lambert_branches_with_certificate():
    sp = rightmost_roots(_scalar(), min_re=-3.5)
    got = np.array([r.value for r in sp.roots])
    ref = np.array([lambertw(-1.0, k) for k in range(-6, 6)])
    ref = ref[ref.real >= -3.5]
    key = lambda z: (-round(z.real, 9), -z.imag)  # noqa: E731
    # scipy.special.lambertw as the independent reference
    assert_allclose(sorted(got, key=key), sorted(ref, key=key), rtol=0, atol=1e-12)
    assert sp.certificate.ok and sp.certificate.count == len(ref)


def test_roots_sorted_by_descending_real_part():
    sp = rightmost_roots(_scalar(), count=5)
    re = [r.re for r in sp.roots]
    assert re == sorted(re, reverse=True)
    assert len(sp.roots) == 6  # count 5 does not cut the third pair
    assert sp.roots[0].im > 0  # conjugate pair: positive imaginary part first


def _pr(kp, kr, a1, a2, tau):
    """ochoa-ortega-2019 Eqs. (44)-(45): closed loop of the PR law on the linearised z chain."""
    a0 = np.array([[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [-kp, 0, -a1, -a2]], float)
    a1m = np.zeros((4, 4))
    a1m[3, 0] = kr
    return DDE(a0, [(tau, a1m)])


def _sigma_star(kp, a1, a2):
    """ochoa-ortega-2019 Eqs. (57)-(59): sigma*, tau*, kr* (smallest positive root of f)."""
    f = [
        4,
        -6 * a2,
        2 * a1 + 3 * a2**2,
        -4 * a2 * a1,
        2 * a1**2 - 12 * kp,
        6 * a2 * kp,
        -2 * a1 * kp,
    ]
    r = np.roots(f)
    sig = min(x.real for x in r if abs(x.imag) < 1e-9 and x.real > 0)
    tau = (4 * sig**3 - 3 * sig**2 * a2 + 2 * sig * a1) / (sig**4 - sig**3 * a2 + sig**2 * a1 + kp)
    kr = sig * (4 * sig**2 - 3 * sig * a2 + 2 * a1) / (tau * np.exp(sig * tau))
    return sig, tau, kr


def test_pr_design_triple_root_is_one_root_of_multiplicity_three():
    kp, a1, a2 = 4.5e7, 5.7e4, 80.0
    sig, tau, kr = _sigma_star(kp, a1, a2)
    # ochoa-ortega-2019 Sec. 6.3, Eqs. (57), (59): sigma* = 28.549535, kr* = 3.330534e7
    assert_allclose([sig, kr], [28.549535, 3.330534e7], rtol=2e-7)
    # Eq. (58) gives tau* = 0.034921742 (0.0349218, sometimes quoted, is one unit high)
    # (paper: 0.0349). See docs/papers-errata.md.
    assert_allclose(tau, 0.0349218, atol=6e-8)
    sp = rightmost_roots(_pr(kp, kr, a1, a2, tau), count=5)
    top = sp.roots[0]
    assert top.multiplicity == 3 and top.confirmed
    # exact design: the cluster mean is -sigma* to rounding
    assert_allclose(top.value, -sig, rtol=1e-13)
    assert count_roots_in_disk(_pr(kp, kr, a1, a2, tau), -sig, 1.0) == 3
    # next pair: -36.51 +- 231.34j (the same chain, tune_pr's closed form and the engine)
    assert_allclose(
        [sp.roots[1].value, sp.roots[2].value], [-36.51 + 231.34j, -36.51 - 231.34j], atol=6e-3
    )
    assert sp.certificate.ok


def test_pr_design_with_paper_rounding_is_still_reported_triple():
    # 7-digit values split the triple root by about 0.6 (rounding of tau at
    # 1.6e-6 relative); it is reported as one cluster of 3 whose mean stays at -sigma*.
    sp = rightmost_roots(_pr(4.5e7, 3.330534e7, 5.7e4, 80.0, 0.0349218), count=5)
    top = sp.roots[0]
    assert top.multiplicity == 3 and top.confirmed
    assert 1e-7 < top.distance < 1e-5
    assert 0.3 < top.spread < 1.0
    # ochoa-ortega-2019 Eq. (57): -sigma* = -28.549535; the cluster mean moves O(rounding) = 1e-4
    assert_allclose(top.value, -28.549535, atol=2e-4)
    assert sp.roots[1].re < top.re


def test_distinct_close_roots_are_not_merged():
    sp = rightmost_roots(DDE([[-1.0, 0.0], [0.0, -1.01]], []), min_re=-5)
    assert [r.multiplicity for r in sp.roots] == [1, 1]
    assert_allclose([r.re for r in sp.roots], [-1.0, -1.01], rtol=1e-14)


def test_exact_double_root_of_a_scalar_dde():
    # x' = a x + b x(t - 1) has a double root s = a - 1 when b = -exp(a - 1)
    a = 0.5
    sp = rightmost_roots(DDE([[a]], [(1.0, [[-np.exp(a - 1.0)]])]), min_re=-3)
    assert sp.roots[0].multiplicity == 2
    assert_allclose(sp.roots[0].value, a - 1.0, rtol=0, atol=1e-12)
    assert sp.certificate.ok and sp.certificate.count == sum(r.multiplicity for r in sp.roots)


def test_jordan_block_is_a_double_root():
    sp = rightmost_roots(DDE([[0.0, 1.0], [-1.0, -2.0]], []), min_re=-5)
    assert [(r.value, r.multiplicity) for r in sp.roots] == [(-1.0 + 0j, 2)]


def test_two_delay_system_against_independent_newton_on_the_scalar_equation():
    # x' = -0.5 x - x(t - 1) + 0.3 x(t - 2.5): Newton on the scalar quasi-polynomial from each
    # root found must stay put, and the certificate must close.
    d = DDE([[-0.5]], [(1.0, [[-1.0]]), (2.5, [[0.3]])])
    sp = rightmost_roots(d, min_re=-1.0)
    assert sp.certificate.ok
    for r in sp.roots:
        s = r.value
        for _ in range(20):
            f = s + 0.5 + np.exp(-s) - 0.3 * np.exp(-2.5 * s)
            fp = 1 - np.exp(-s) + 0.75 * np.exp(-2.5 * s)
            s -= f / fp
        assert_allclose(r.value, s, rtol=0, atol=1e-12)


def test_rectangle_count_and_bound():
    d = _scalar()
    # two Lambert roots with -1 < Re s, |Im s| < 3
    assert count_roots_in_rectangle(d, -1.0, 1.0, -3.0, 3.0) == 2
    assert count_roots_in_rectangle(d, -3.0, 1.0, -10.0, 10.0) == 4
    y = root_bound(d, -2.5)
    assert_allclose(y, np.exp(2.5), rtol=1e-14)  # |s| <= |A1| e^{-min_re tau}


def test_ig_eigenvalues_converge_spectrally():
    lam = ig_eigenvalues(_scalar(), 20)
    near = lam[np.argmin(np.abs(lam - LAMBERT[0]))]
    # Chebyshev collocation of the generator, N = 20: already 1e-10 accurate for the first pair
    assert abs(near - lambertw(-1.0, 0)) < 1e-10


def test_ode_case():
    sp = rightmost_roots(DDE([[0.0, 1.0], [-4.0, -0.4]], []), min_re=-1)
    assert_allclose(
        sorted(r.im for r in sp.roots), [-np.sqrt(4 - 0.04), np.sqrt(4 - 0.04)], rtol=1e-14
    )
    assert sp.certificate.ok


def test_bad_arguments():
    with pytest.raises(ModelError, match="^min_re"):
        rightmost_roots(_scalar(), min_re=float("nan"))
    with pytest.raises(ModelError, match="^min_re"):
        rightmost_roots(_scalar(), min_re=-1e4)
    with pytest.raises(ModelError, match="^count"):
        rightmost_roots(_scalar(), count=0)


@pytest.mark.parametrize("seed", range(5))
def test_random_two_delay_systems_are_certified(seed):
    # dense root chains (two delays, 0.7 and 1.9) right of Re s = -2: every root accurate, the
    # count confirmed by an independent rectangle count with a different left edge
    rng = np.random.default_rng(seed)
    n = 1 + seed % 3
    a0, a1, a2 = rng.normal(size=(3, n, n))
    d = DDE(a0, [(0.7, a1), (1.9, 0.5 * a2)])
    sp = rightmost_roots(d, min_re=-2.0)
    assert sp.certificate.ok
    assert max(r.backward_error for r in sp.roots) < 1e-12
    x0 = -1.5
    inside = [r for r in sp.roots if r.re > x0]
    if all(abs(r.re - x0) > 1e-3 for r in sp.roots):
        y = sp.certificate.region[3]
        assert count_roots_in_rectangle(d, x0, y, -y, y) == sum(r.multiplicity for r in inside)


# --------------------------------------------------------------------------- larger systems
@pytest.mark.parametrize("a, b, tau", [(-0.5, -1.2, 0.8), (0.3, -2.0, 1.5), (-1.0, 0.7, 2.0)])
def test_scalar_dde_roots_are_lambert_w_branches(a, b, tau):
    # x' = a x + b x(t - tau): s = a + W_k(b tau e^{-a tau}) / tau (every branch k); reference
    # scipy.special.lambertw, 1e-12 relative
    sp = rightmost_roots(DDE([[a]], [(tau, [[b]])]), min_re=a - 2.0)
    assert sp.certificate.ok
    ref = np.array([a + lambertw(b * tau * np.exp(-a * tau), k) / tau for k in range(-200, 200)])
    ref = ref[ref.real >= sp.certificate.region[0]]
    got = np.array([r.value for r in sp.roots])
    assert got.size == ref.size == sp.certificate.count
    for z in got:
        assert np.min(np.abs(ref - z)) <= 1e-12 * abs(z)


def _cheb_matrix(n):
    """Trefethen, Spectral Methods in MATLAB (2000), cheb.m: points cos(j pi / n) and D."""
    x = np.cos(np.pi * np.arange(n + 1) / n)
    c = np.r_[2.0, np.ones(n - 1), 2.0] * (-1.0) ** np.arange(n + 1)
    dx = x[:, None] - x[None, :]
    d = np.outer(c, 1.0 / c) / (dx + np.eye(n + 1))
    return x, d - np.diag(d.sum(axis=1))


def _chain(nm, m, k=100.0, c=0.1, kp=50.0, kd=5.0, tau0=0.01):
    """Spring-mass chain (docs/spectrum.md): nm unit masses, fixed-free, springs k, dampers c;
    m collocated delayed PD loops u_j = -kp q_a(t - tau_j) - kd q_a'(t - tau_j) on masses
    a = j nm // m, tau_j = tau0 (1 + j / 2)."""
    kk = np.diag(np.r_[2 * k * np.ones(nm - 1), k]) - k * (np.eye(nm, k=1) + np.eye(nm, k=-1))
    cc = np.diag(np.r_[2 * c * np.ones(nm - 1), c]) - c * (np.eye(nm, k=1) + np.eye(nm, k=-1))
    b = np.zeros((nm, m))
    fb = []
    for j in range(m):
        a = j * nm // m
        b[a, j] = 1.0
        gq, gv = np.zeros((m, nm)), np.zeros((m, nm))
        gq[j, a], gv[j, a] = -kp, -kd
        fb.append(Feedback(tau0 * (1 + 0.5 * j), gq, gv))
    return DDE.from_mechanical(np.eye(nm), cc, kk, b, fb)


def test_compressed_collocation_has_the_full_collocations_eigenvalues():
    # The full Breda-Maset-Vermiglio collocation (n (N + 1) rows, built here from Trefethen's
    # cheb) against ig_eigenvalues' n + r N rows: the same eigenvalues except (n - r) N copies
    # of the differentiation block's own (independent construction; 1e-9 relative)
    d = _chain(4, 2)  # n = 8, two rank-1 delays: r = 2
    n, N, tau = d.n, 12, d.tau_max
    x, dm = _cheb_matrix(N)
    big = np.kron(dm, np.eye(n)) * (2.0 / tau)
    big[:n, :] = 0.0
    big[:n, :n] = d.A0
    for t, a in d.delays:
        xi = 1.0 - 2.0 * t / tau  # barycentric interpolation weights at theta = -t
        hit = np.isclose(xi, x, rtol=0, atol=1e-15)
        if hit.any():
            w = hit.astype(float)
        else:
            w = (-1.0) ** np.arange(N + 1) * np.r_[0.5, np.ones(N - 1), 0.5] / (xi - x)
        big[:n, :] += np.kron(w[None, :] / w.sum(), a)
    full = np.linalg.eigvals(big)
    comp = ig_eigenvalues(d, N)
    assert comp.size == n + 2 * N
    decoupled = np.linalg.eigvals(dm[1:, 1:] * (2.0 / tau))
    expect = np.concatenate([comp] + [decoupled] * (n - 2))
    for z in full:
        assert np.min(np.abs(expect - z)) <= 1e-9 * max(1.0, abs(z))


@pytest.mark.parametrize("nm, m", [(10, 1), (20, 8)])
def test_spring_mass_chains_against_tdcpy(nm, m):
    # tdcpy 0.0.1 (Wu-Michiels 2012 spectral discretisation + Newton) as the independent peer:
    # its documented accuracy on simple roots is 1e-12..8e-10, hence 1e-8 relative here
    tdcpy = pytest.importorskip("tdcpy")
    d = _chain(nm, m)
    sp = rightmost_roots(d, count=10)
    assert sp.certificate.ok and all(r.confirmed and r.multiplicity == 1 for r in sp.roots)
    assert max(r.backward_error for r in sp.roots) < 1e-14
    mats = [np.asarray(d.A0)] + [np.asarray(a) for _, a in d.delays]
    peer, _ = tdcpy.roots(
        tdcpy.RDDE(A=mats, hA=[0.0] + [t for t, _ in d.delays]), r=sp.certificate.region[0]
    )
    peer = np.asarray(peer)
    peer = peer[np.abs(peer.imag) <= sp.certificate.region[3]]
    assert peer.size == sp.certificate.count
    for r in sp.roots:
        assert np.min(np.abs(peer - r.value)) <= 1e-8 * abs(r.value)
    # an independent rectangle count with another left edge agrees with the roots found
    x0 = (
        0.5 * (sp.roots[3].re + sp.roots[4].re)
        if abs(sp.roots[3].re - sp.roots[4].re) > 1e-6
        else None
    )
    if x0 is not None:
        y = sp.certificate.region[3]
        inside = sum(1 for r in sp.roots if r.re > x0)
        assert count_roots_in_rectangle(d, x0, y, -y, y) == inside


def test_close_distinct_roots_of_a_delay_system_stay_separate_and_accurate():
    # two decoupled x' = b x(t - 1) with b = -1 and -1.0001: the Lambert roots W_k(b) move by
    # ~1e-4 relative, a change no 1e-5 perturbation undoes; reference scipy.special.lambertw
    d = DDE(np.zeros((2, 2)), [(1.0, np.diag([-1.0, -1.0001]))])
    sp = rightmost_roots(d, min_re=-2.5)
    assert sp.certificate.ok and all(r.multiplicity == 1 for r in sp.roots)
    ref = np.array([lambertw(b, k) for b in (-1.0, -1.0001) for k in (-2, -1, 0, 1)])
    got = np.array([r.value for r in sp.roots])
    assert got.size == ref.size
    for z in ref:
        assert np.min(np.abs(got - z)) <= 1e-12 * abs(z)


def test_published_test_systems_against_tdcpy():
    # Verheyden, Luzyanina, Roose (2008), 4 states, one delay: 67 roots right of Re s = -2.5
    # (the peer counts the same 67); Wu, Michiels (2012), their three-delay example. Peer: tdcpy
    # 0.0.1 (1e-12..8e-10 on simple roots), 1e-8 relative
    tdcpy = pytest.importorskip("tdcpy")
    a0 = [[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, -10, -4], [0, 0, 4, -10]]
    a1 = [[3, 3, 3, 3], [0, -1.5, 0, 0], [0, 0, 3, -5], [0, 5, 5, 5]]
    wa = [
        [[-9.6713, -9.7546, -9.4913], [1.8381, 1.7961, 9.5716], [1.3647, -2.7957, -7.3561]],
        [[1.0115, -9.3006, 5.3222], [7.2688, -1.1960, 9.9968], [3.6508, -1.2035, -4.8507]],
        [[7.7163, 4.5911, -5.5072], [-9.0056, -0.0260, -7.5404], [-3.3669, 0.9332, -0.2958]],
        [[7.4808, -7.2571, 9.4377], [2.8285, -7.1768, -1.4221], [-1.0353, 9.6519, 5.1208]],
    ]
    cases = [
        (DDE(np.array(a0, float), [(1.0, np.array(a1, float))]), {"min_re": -2.5}, 67),
        (
            DDE(
                np.array(wa[0]),
                [(t, np.array(a)) for t, a in zip((0.1, 0.15, 0.25), wa[1:], strict=True)],
            ),
            {"count": 10},
            None,
        ),
    ]
    for d, kw, expect in cases:
        sp = rightmost_roots(d, **kw)
        assert sp.certificate.ok
        if expect is not None:
            assert sp.certificate.count == expect
        mats = [np.asarray(d.A0)] + [np.asarray(a) for _, a in d.delays]
        hs = [0.0] + [t for t, _ in d.delays]
        peer, _ = tdcpy.roots(tdcpy.RDDE(A=mats, hA=hs), r=sp.certificate.region[0])
        peer = np.asarray(peer)
        peer = peer[np.abs(peer.imag) <= sp.certificate.region[3]]
        assert peer.size == sp.certificate.count
        for r in sp.roots:
            assert np.min(np.abs(peer - r.value)) <= 1e-8 * abs(r.value)
