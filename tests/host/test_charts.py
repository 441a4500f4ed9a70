"""D-subdivision charts: PD on the two-mass arm (Szaksz & Stepan 2021) and PID + TDF on the
LuGre motion stage (Gupta, Wang & Barry 2020), with root counts checked by the spectrum engine."""

import csv
import json
import math
import re

import numpy as np
import pytest
from numpy.testing import assert_allclose
from tauctl.charts import (
    PidTdfPlant,
    pd_alpha_cr1,
    pd_chart,
    pd_d_curves,
    pd_kp_max,
    pd_quasipolynomial,
    pid_tdf_chart,
    pid_tdf_hopf,
    pid_tdf_k0,
    pid_tdf_omega1,
    pid_tdf_quasipolynomial,
    write_chart,
)
from tauctl.cli import main
from tauctl.errors import ModelError
from tauctl.rootcount import OnBoundary, QuasiPolynomial, count_roots_batch, count_roots_right
from tauctl.spectrum import rightmost_roots


def _engine_count(qp: QuasiPolynomial) -> int:
    sp = rightmost_roots(qp.to_dde(), min_re=0.0)
    return sum(r.multiplicity for r in sp.roots if r.re > 0)


def test_alpha_cr1():
    # Szaksz-Stepan 2021 Eq. (18): alpha_cr1 = pi / (2 sqrt(1 + mu)) = 1.110721 for mu = 1
    assert_allclose(pd_alpha_cr1(1.0), 1.110721, atol=5e-7)
    # the stable domain shrinks to nothing there (Fig. 4): present just below, absent just above
    below = pd_kp_max(1.10, 1.0)
    assert below is not None and below.kp < 0.01
    assert pd_kp_max(1.12, 1.0) is None


def test_d_curves_are_roots_on_the_axis():
    # every point of Eqs. (13)-(14) makes Eq. (12) vanish at l = i w
    for cv in pd_d_curves(0.5, 1.0)[1:]:
        for w, kp, kd in list(zip(cv.omega, cv.x, cv.y, strict=True))[:: max(1, cv.x.size // 25)]:
            qp = pd_quasipolynomial(kp, kd, 0.5, 1.0)
            assert abs(qp(1j * w)) <= 1e-10 * qp.magnitude_scale(np.array([1j * w]))[0]


def test_pd_chart_counts_match_spectrum_engine(tmp_path):
    # Fig. 3 (alpha = 0.5, mu = 1): one D-shaped stable region right of the static line kp = 0
    ch = pd_chart(0.5, 1.0, (-0.3, 1.0), (-0.5, 2.0), n=41, kp_max=True)
    stable = [r for r in ch.regions if r.count == 0]
    assert len(stable) == 1
    assert 0 < stable[0].x < 0.42 and 0 < stable[0].y < 1.4
    # independent method (Chebyshev IG + Newton + certificate) on a sample of grid points
    rng = np.random.default_rng(5)
    for _ in range(8):
        j, i = rng.integers(0, 41, size=2)
        if ch.counts[j, i] < 0:
            continue
        qp = pd_quasipolynomial(ch.x[i], ch.y[j], 0.5, 1.0)
        assert ch.counts[j, i] == _engine_count(qp)
    paths = write_chart(ch, tmp_path)
    with open(paths["grid_csv"]) as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["kp", "kd", "count", "region"] and len(rows) == 1 + 41 * 41
    assert (tmp_path / "pd_alpha0.5_mu1.png").stat().st_size > 10_000


def test_kp_max_is_rightmost_stable_point():
    km = pd_kp_max(0.5, 1.0)
    assert not km.corner
    # a smooth maximum of kp(w) on the D-curve (dkp/dw = 0) ...
    f = lambda w: (1 - 0.25 / (w * w - 0.25)) * w * w * math.cos(w)  # noqa: E731
    h = 1e-6
    assert abs((f(km.omega + h) - f(km.omega - h)) / (2 * h)) < 1e-6
    # ... stable just left of it, unstable just right
    assert count_roots_right(pd_quasipolynomial(km.kp - 1e-4, km.kd, 0.5, 1.0)) == 0
    assert count_roots_right(pd_quasipolynomial(km.kp + 1e-4, km.kd, 0.5, 1.0)) == 2


def test_second_stable_domain_eq21_and_hopf_hopf_point():
    # Eq. (21): best second-domain design k = 12.4 m2/tau^2 (alpha^2 = 12.4), Kp = 1.16 m1/tau^2
    km = pd_kp_max(math.sqrt(12.4), 1.0)
    assert_allclose(km.kp, 1.16, atol=5e-3)
    # Sec. 5 / Fig. 4: at alpha = 3.5 the stable boundary has a Hopf-Hopf point with
    # w1 = 1.029 and w2 = 4.578 -- it is the rightmost point of the domain (a corner)
    km = pd_kp_max(3.5, 1.0)
    assert km.corner
    assert_allclose(km.omega, 1.029, atol=5e-4)
    # the second frequency: the other branch passes through the same (kp, kd)
    qp = pd_quasipolynomial(km.kp, km.kd, 3.5, 1.0)
    w = np.linspace(3.6, 6.0, 24001)
    k = int(np.argmin(np.abs(qp(1j * w))))
    assert_allclose(w[k], 4.578, atol=1e-3)
    assert abs(qp(1j * w[k])) < 1e-3 * qp.magnitude_scale(np.array([1j * w[k]]))[0]


def test_pid_tdf_hopf_point():
    # Gupta et al. 2020 Eqs. (24)-(25) (factor 2 restored) at K0 = 0.5, zeta = 0.2, ki = 0.1
    # (Table 1 plant): T_cr = 2.866951, w = 1.361444
    plant = PidTdfPlant(zeta=0.2, ki=0.1)
    h = pid_tdf_hopf(0.5, plant, T_max=10.0)
    assert_allclose(h[0].T, 2.866951, atol=5e-7)
    assert_allclose(h[0].omega, 1.361444, atol=5e-7)
    assert h[0].direction == 1
    # stable below T_cr, a pair in the right half-plane above (cf. Fig. 8: T = 2.8714 stable,
    # 2.8716 unstable with the paper's T_cr = 2.8715)
    assert count_roots_right(pid_tdf_quasipolynomial(h[0].T - 1e-4, 0.5, plant)) == 0
    assert count_roots_right(pid_tdf_quasipolynomial(h[0].T + 1e-4, 0.5, plant)) == 2
    # and the spectrum engine puts a root on the imaginary axis there
    sp = rightmost_roots(pid_tdf_quasipolynomial(h[0].T, 0.5, plant).to_dde(), count=2)
    assert_allclose(sp.roots[0].value, 1j * 1.361444, atol=1e-6)


def test_pid_tdf_eq24_lacks_factor_two():
    # errata: Eq. (24) as printed is twice the K0 on the Hopf boundary
    plant = PidTdfPlant(zeta=0.2, ki=0.1)
    w = 1.3614440537776398
    k = plant.coefficients()
    a1, a2, c, ki = k["a1"], k["a2"], k["c"], plant.ki
    num = (
        w**8
        + (a1**2 - 2 * a2) * w**6
        + (-2 * c * a1 + a2**2 + 2 * ki * c - 2 * ki * a1) * w**4
        + (c**2 + 2 * ki * c + ki**2 - 2 * ki * c * a2) * w**2
        + c**2 * ki**2
    )
    den = w**6 + (c * a1 - a2) * w**4 - w**2 * c**2
    printed = num / den  # Eq. (24) transcribed term by term
    assert_allclose(printed, pid_tdf_k0(w, plant, printed=True), rtol=1e-13)
    assert_allclose(printed, 1.0, rtol=1e-12)
    assert_allclose(pid_tdf_k0(w, plant), 0.5, rtol=1e-12)
    # with the printed K0 = 1 no delay makes l = i w a root: |1 - W/K0| must be 1 (= |e^{-iwT}|)
    P, G = plant.polynomials()
    W = -np.polyval(P, 1j * w) / np.polyval(G, 1j * w)
    assert abs(abs(1 - W / printed) - 1) > 0.1
    assert_allclose(abs(1 - W / 0.5), 1.0, rtol=1e-12)


def test_omega1_is_zero_of_eq24_denominator():
    # Eq. (27) (corrected: no stray w^2 under the root) is the zero of Eq. (24)'s denominator
    plant = PidTdfPlant(zeta=0.05, ki=0.001)
    w1 = pid_tdf_omega1(plant)
    k = plant.coefficients()
    den = w1**6 + (k["c"] * k["a1"] - k["a2"]) * w1**4 - w1**2 * k["c"] ** 2
    assert abs(den) < 1e-13 * w1**2 * k["c"] ** 2
    # c a1 - a2 = c^2 + v g1 h0 h2 - 1 does not involve zeta or ki, so neither does w1 (the
    # lobe ends 0.99758, 0.99779 quoted in Sec. 5.1 sit next to it; see docs/papers-errata.md)
    assert_allclose(pid_tdf_omega1(PidTdfPlant(zeta=0.2, ki=0.4)), w1, rtol=1e-14)
    assert_allclose(w1, 0.997756, atol=5e-7)
    # K0 has a simple pole there: positive just above, negative just below
    assert pid_tdf_k0(w1 * (1 + 1e-9), plant) > 1e3 * pid_tdf_k0(1.1 * w1, plant) > 0
    assert pid_tdf_k0(w1 * (1 - 1e-9), plant) < -1e3


def test_pid_tdf_chart_counts_match_spectrum_engine():
    plant = PidTdfPlant(zeta=0.2, ki=0.1)
    ch = pid_tdf_chart(plant, (0.0, 8.0), (0.0, 1.2), n=25)
    assert any(r.count == 0 for r in ch.regions)
    for j, i in ((3, 4), (12, 12), (20, 5), (22, 22), (8, 18)):
        qp = pid_tdf_quasipolynomial(ch.x[i], ch.y[j], plant)
        assert ch.counts[j, i] == _engine_count(qp)


def test_batch_matches_single_counts():
    rng = np.random.default_rng(1)
    kp = rng.uniform(-0.5, 2, 60)
    kd = rng.uniform(-1, 3, 60)
    c0 = np.broadcast_to([1.0, 0.0, 0.5, 0.0, 0.0], (60, 5))
    c1 = np.stack([kd, kp, 0.25 * kd, 0.25 * kp], axis=1)
    batch = count_roots_batch([c0, c1], [0.0, 1.0])
    single = [
        count_roots_right(pd_quasipolynomial(a, b, 0.5, 1.0)) for a, b in zip(kp, kd, strict=True)
    ]
    assert batch.tolist() == single


def test_bad_input():
    with pytest.raises(ModelError, match="alpha"):
        pd_quasipolynomial(0.1, 0.1, -0.5, 1.0)
    with pytest.raises(ModelError, match="mu"):
        pd_alpha_cr1(float("nan"))
    with pytest.raises(ModelError, match="v_rv"):
        PidTdfPlant(v_rv=-0.1)
    with pytest.raises(ModelError, match="T"):
        pid_tdf_quasipolynomial(-1.0, 0.5, PidTdfPlant())
    with pytest.raises(ModelError, match="delays"):
        count_roots_batch([np.ones((2, 3)), np.ones((2, 2))], [0.0, np.array([1.0, np.nan])])


def test_cli_chart(tmp_path, capsys):
    assert (
        main(
            [
                "chart",
                "pid-tdf",
                "--grid",
                "21",
                "--T-range",
                "0:6",
                "--out",
                str(tmp_path),
                "--json",
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert_allclose(out["hopf"]["points"][0]["T"], 2.866951, atol=5e-7)
    assert (tmp_path / "pid_tdf_zeta0.2_ki0.1.png").exists()
    assert main(["chart", "pd", "--alpha", "0.5", "--grid", "3", "--out", str(tmp_path)]) == 2
    assert "--grid" in capsys.readouterr().err


def test_chart_regions_follow_the_d_curves_and_are_numbered_from_the_largest():
    # Szaksz-Stepan Fig. 3 (alpha = 0.5, mu = 1): the grid has a column on the static D-curve
    # kp = 0 (every point there has a root at s = 0, count -1); the raster between the curves
    # must have a count everywhere, with its borders on the curves, not on the grid cells
    ch = pd_chart(0.5, 1.0, (-0.25, 1.0), (-0.5, 2.5), n=26, kp_max=False)
    assert np.any(ch.counts[:, np.argmin(np.abs(ch.x))] == -1)
    ras = ch.raster
    assert ras is not None and ras.fallback == 0
    assert np.all(ras.counts >= 0)
    # ids 1..n by decreasing area; counts at random raster pixels equal an independent count
    assert [r.id for r in ch.regions] == list(range(1, len(ch.regions) + 1))
    areas = [r.area for r in ch.regions]
    assert areas == sorted(areas, reverse=True) and abs(sum(areas) - 1) < 1e-12
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(40):
        j, i = rng.integers(0, ras.x.size, size=2)
        qp = pd_quasipolynomial(ras.x[i], ras.y[j], 0.5, 1.0)
        try:
            exact = count_roots_right(qp)
        except OnBoundary:  # a pixel centre on a D-curve: no count to compare
            continue
        # a pixel within 2 raster pixels of a curve may take its neighbour's count
        dx = ras.x[1] - ras.x[0]
        near = any(
            np.nanmin(np.hypot(cv.x - ras.x[i], (cv.y - ras.y[j]) * dx / (ras.y[1] - ras.y[0])))
            < 2 * dx
            for cv in ch.curves
        )
        if not near:
            assert ras.counts[j, i] == exact, (ras.x[i], ras.y[j])
            checked += 1
    assert checked >= 30
    # the stable region sits right of kp = 0 up to the first raster column, not a cell later
    k0 = int(np.argmin(np.abs(ras.x - 0.01)))
    jj = int(np.argmin(np.abs(ras.y - 0.8)))
    assert ras.counts[jj, k0] == 0
    stable = [r for r in ch.regions if r.count == 0]
    assert len(stable) == 1 and 0 < stable[0].x < 0.42


def test_chart_text_lists_consecutive_region_ids(tmp_path, capsys):
    rc = main(["chart", "pd", "--alpha", "0.5", "--grid", "21", "--out", str(tmp_path)])
    assert rc == 0
    out = capsys.readouterr().out
    ids = [int(m.group(1)) for m in re.finditer(r"^  region (\d+):", out, re.M)]
    assert ids and ids == list(range(1, len(ids) + 1))
