"""Timing margins of the firmware's sampled loop: the jitter margin and the delay margin.

The jitter margin is the largest J such that the loop stays stable for *every* time-varying
extra actuation delay delta(t) in [0, J] (each command takes effect up to J later than
scheduled, the actuator holding the newest command that has arrived, as the simulator's
``[timing] act_jitter`` does). It comes from the small-gain bound of Kao & Lincoln (Automatica
40, 2004) applied to the sampled loop as Cervin et al. (RTCSA 2004) do for the jitter margin:

- The jitter adds e(t) = u(t - delta(t)) - u(t) to the plant input. With z_k the jump of the
  held command at its scheduled switching instant, e is a sum of pulses of height -z_k and width
  <= J, at most M = ceil(J / Ts) of them pending at any time, so (Cauchy-Schwarz)
  ||e||_2^2 <= M J ||z||_2^2: the operator z -> e has gain <= sqrt(M J) (the sampled form of
  Kao & Lincoln's ||Delta o 1/s|| <= delta_max).
- The loop maps e back to z: lifted over one period, e_k in L2[0, Ts] enters the loop state
  X_{k+1} = Phi X_k + E (B_e e_k) through B_e e_k = int_0^Ts exp(A (Ts - t)) B e_k(t) dt (and
  the same integral up to a mid-period sampling instant for a fractional sensing delay), so
  ||G(e^{iw})||^2 = G0(w) W G0(w)^H with G0 = Cz (e^{iw} I - Phi)^{-1} E + Dz and W the Gram
  matrix of B_e (Van Loan's matrix exponential, IEEE TAC 1978).
- Small gain: stable if M J gamma^2 < 1, gamma = sup_w ||G(e^{iw})||; the margin is the largest
  such J.

For P = 1/s with C = K this gives J -> 1/K as Ts -> 0 (Kao & Lincoln's continuous bound; the
sampled loop at Ts gives min over M of M Ts, (2 - K Ts)^2 / (4 K^2 Ts M)), against the
constant-delay margin pi / (2 K).

The delay margin is the smallest constant extra actuation delay at which the sampled loop (the
exact one-period map with the fractional delay) loses stability: a constant delay in [0, J] is
one of the time-varying ones, so the search starts at J and steps up geometrically until the
spectral radius reaches 1, then bisects.

Only the part of the loop the jitter acts on is analysed: the states that the plant input
reaches and that reach the command (a structural reduction of Phi; modes outside it, such as a
free integrator that no gain feeds back, are neither excited nor fed back by the jitter).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize

from .errors import ScenarioError
from .models import linear_plant
from .numerics import single_thread_blas
from .quantize import FirmwareConfig
from .sampled import SampledLoop, firmware_loop, sampled_loop
from .scenario import Scenario

__all__ = ["Margins", "margins", "jitter_margin", "delay_margin", "loop_gain"]

_EPS = np.finfo(float).eps
#: Largest analysed loop state (after the structural reduction) for the margins: the loop gain
#: needs a dense Schur form of it, O(m^3); a delay line of thousands of samples is beyond it.
MAX_STATES = 1200


@dataclass(frozen=True)
class Margins:
    """Timing margins of one loop.

    Attributes
    ----------
    jitter : float
        Jitter margin J [s] (0 if the loop is not stable).
    delay : float
        Delay margin [s]: smallest constant extra actuation delay that destabilises the loop
        (inf if none up to ``delay_cap``).
    gamma : float
        sup_w ||G(e^{iw})|| [1/sqrt(s)]: gain from the plant-input disturbance (L2) to the
        command jumps (l2).
    omega : float
        Frequency of that supremum [rad/s].
    pending : int
        M = ceil(J / Ts) at the margin.
    stable : bool
        The analysed loop's spectral radius is < 1.
    delay_cap : float
        Largest constant delay searched [s].
    Ts : float
    """

    jitter: float
    delay: float
    gamma: float
    omega: float
    pending: int
    stable: bool
    delay_cap: float
    Ts: float
    note: str = ""

    def as_dict(self) -> dict:
        def num(x: float):
            return x if math.isfinite(x) else ("inf" if x > 0 else None)  # nan: not computed

        out = {
            "jitter_margin": num(self.jitter),
            "delay_margin": num(self.delay),
            "gamma": num(self.gamma),
            "omega": self.omega,
            "pending": self.pending,
            "stable": self.stable,
            "delay_cap": self.delay_cap,
            "method": "Kao-Lincoln small-gain bound on the sampled loop (Cervin et al. 2004); "
            "delay margin from the exact sampled loop with the extra delay",
        }
        if self.note:
            out["note"] = self.note
        return out


def _split(x: float) -> tuple[int, float]:
    w = math.floor(x + 1e-9)
    f = x - w
    return int(w), (0.0 if f < 1e-9 else f)


def _gram(a: np.ndarray, b: np.ndarray, h: float) -> np.ndarray:
    """int_0^h exp(A s) B B^T exp(A^T s) ds (Van Loan 1978)."""
    n = a.shape[0]
    big = np.zeros((2 * n, 2 * n))
    big[:n, :n] = -a
    big[:n, n:] = b @ b.T
    big[n:, n:] = a.T
    f = scipy.linalg.expm(big * h)
    w = f[n:, n:].T @ f[:n, n:]
    return 0.5 * (w + w.T)


def _jitter_channels(sc: Scenario, loop: SampledLoop):
    """(E, W, Cz, Dz): where the lifted disturbance enters X (columns of E), its Gram matrix,
    and the command jump z_k = Cz X_k + Dz (B_e e_k)."""
    plant = linear_plant(sc)
    ts = loop.Ts
    m = loop.Phi.shape[0]
    n = plant.n
    a, b = plant.A, plant.B.reshape(n, 1)
    o_x, _ = loop.blocks["x"]
    ms, phs = _split(sc.sensor.delay / ts)
    cols = [o_x + i for i in range(n)]
    w_full = _gram(a, b, ts)
    if phs > 0 and "w" in loop.blocks:  # the mid-period sample w_{k+1} sees e up to c
        c = (1.0 - phs) * ts
        ycap = np.vstack([plant.Cq, plant.Cv])
        wc = _gram(a, b, c)
        phi_rest = scipy.linalg.expm(a * (ts - c))
        o_w, _ = loop.blocks["w"]
        cols += [o_w + i for i in range(ycap.shape[0])]
        w_xw = phi_rest @ wc @ ycap.T
        w_full = np.block([[w_full, w_xw], [w_xw.T, ycap @ wc @ ycap.T]])
    e = np.zeros((m, len(cols)))
    e[cols, np.arange(len(cols))] = 1.0
    # the held command's history: U(0) = Cu X_k, U(j) = u[k-j] for 1 <= j <= nu
    nu = loop.blocks.get("u", (0, 0))[1]

    def hist(j: int) -> np.ndarray:
        if j == 0:
            return loop.Cu.copy()
        row = np.zeros(m)
        row[loop.blocks["u"][0] + j - 1] = 1.0
        return row

    dtot = (ts if sc.loop.computation_delay else 0.0) + sc.actuator.delay
    la, tha = _split(dtot / ts)
    dz = np.zeros(len(cols))
    if tha > 0 or la + 1 <= nu:
        cz = hist(la) - hist(la + 1)  # jump u_{k-la} - u_{k-la-1} inside period k
    elif la >= 1:
        cz = hist(la - 1) - hist(la)  # the jump at t_{k+1}: u_{k+1-la} - u_{k-la}
    else:
        cz = loop.Cu @ loop.Phi - loop.Cu  # u_{k+1} - u_k, through X_{k+1}
        dz = loop.Cu @ e
    return e, w_full, cz, dz


def _reduce(phi: np.ndarray, e: np.ndarray, cz: np.ndarray) -> np.ndarray:
    """Indices of X that the disturbance reaches and that reach z (graph of Phi's nonzeros)."""
    m = phi.shape[0]
    nz = phi != 0.0
    fwd = np.zeros(m, bool)
    fwd[np.flatnonzero(np.any(e != 0.0, axis=1))] = True
    stack = list(np.flatnonzero(fwd))
    while stack:  # j -> i when Phi[i, j] != 0
        j = stack.pop()
        for i in np.flatnonzero(nz[:, j] & ~fwd):
            fwd[i] = True
            stack.append(i)
    bwd = np.zeros(m, bool)
    bwd[np.flatnonzero(cz != 0.0)] = True
    stack = list(np.flatnonzero(bwd))
    while stack:
        i = stack.pop()
        for j in np.flatnonzero(nz[i, :] & ~bwd):
            bwd[j] = True
            stack.append(j)
    keep = np.flatnonzero(fwd & bwd)
    return keep


def loop_gain(sc: Scenario, loop: SampledLoop) -> tuple[float, float, bool]:
    """(gamma, omega, stable): sup over the Nyquist band of ||G(e^{iw Ts})|| and where."""
    e, w, cz, dz = _jitter_channels(sc, loop)
    keep = _reduce(loop.Phi, e, cz)
    if keep.size == 0:
        return float(np.sqrt(max(dz @ w @ dz, 0.0))), 0.0, True
    phi = loop.Phi[np.ix_(keep, keep)]
    ek, czk = e[keep], cz[keep]
    t, q = scipy.linalg.schur(phi.astype(complex), output="complex")
    lam = np.diag(t)
    rho = float(np.max(np.abs(lam)))
    if not rho < 1.0:
        return math.inf, 0.0, False
    cq = czk @ q  # row
    qe = q.conj().T @ ek
    ts = loop.Ts

    def g2(theta: float) -> float:
        zz = np.exp(1j * theta)
        # cz (z I - Phi)^{-1} E = cq (z I - T)^{-1} Q^H E: one triangular solve
        y = scipy.linalg.solve_triangular(
            zz * np.eye(t.shape[0]) - t, qe, lower=False, check_finite=False
        )
        g0 = cq @ y + dz
        return float(np.real(g0 @ w @ g0.conj()))

    # grid: uniform over [0, pi] plus points near the angles of the eigenvalues close to the
    # circle (their peaks are 1 - |z| wide), then a bounded local refinement of the best ones
    grid = list(np.linspace(0.0, math.pi, 257))
    for z in lam[np.abs(lam) > 0.5]:
        ang, width = abs(float(np.angle(z))), max(1.0 - abs(z), 1e-6)
        grid += [min(math.pi, max(0.0, ang + k * width)) for k in (-2, -1, -0.5, 0, 0.5, 1, 2)]
    grid = np.unique(np.array(grid))
    vals = np.array([g2(th) for th in grid])
    best_th, best = float(grid[int(np.argmax(vals))]), float(np.max(vals))
    for i in np.argsort(vals)[-6:]:
        lo = max(0.0, grid[max(i - 1, 0)])
        hi = min(math.pi, grid[min(i + 1, grid.size - 1)])
        if hi <= lo:
            continue
        r = scipy.optimize.minimize_scalar(
            lambda x: -g2(x), bounds=(lo, hi), method="bounded", options={"xatol": 1e-10}
        )
        if -r.fun > best:
            best, best_th = float(-r.fun), float(r.x)
    return math.sqrt(max(best, 0.0)), best_th / ts, True


def jitter_margin(gamma: float, ts: float) -> tuple[float, int]:
    """Largest J with ceil(J / Ts) J gamma^2 < 1, and that ceil (see the module docstring)."""
    if not math.isfinite(gamma):
        return 0.0, 0
    if gamma == 0.0:
        return math.inf, 0
    c = 1.0 / gamma**2
    best, best_m = 0.0, 1
    mm = 1
    while (mm - 1) * ts < c / mm:
        j = min(mm * ts, c / mm)
        if j > best:
            best, best_m = j, mm
        mm += 1
        if mm > 10**7:
            break
    return best * (1.0 - 1e-12), best_m


def _radius(sc: Scenario, cfg: FirmwareConfig, extra: float) -> float:
    s2 = dataclasses.replace(
        sc, actuator=dataclasses.replace(sc.actuator, delay=sc.actuator.delay + extra)
    )
    lp = sampled_loop(s2, cfg.physical_gains(), cfg.delay_samples())
    e, _, cz, _ = _jitter_channels(s2, lp)
    keep = _reduce(lp.Phi, e, cz)
    if keep.size == 0:
        return 0.0
    sub = lp.Phi[np.ix_(keep, keep)]
    return float(np.max(np.abs(scipy.linalg.eigvals(sub, check_finite=False))))


def delay_margin(
    sc: Scenario, cfg: FirmwareConfig, start: float, cap: float, *, rtol: float = 1e-4
) -> float:
    """Smallest constant extra actuation delay in (start, cap] with spectral radius >= 1 (inf if
    none on the geometric grid start * 1.15^k); bisected to ``rtol``."""
    ts = 1.0 / sc.loop.rate
    lo = max(start, 0.0)
    if _radius(sc, cfg, lo) >= 1.0:
        return lo
    step = max(lo * 0.15, ts / 4)
    hi = lo + step
    while True:
        if hi > cap:
            return math.inf
        if _radius(sc, cfg, hi) >= 1.0:
            break
        lo, hi = hi, hi + max(hi * 0.15, ts / 4)
    while hi - lo > rtol * hi:
        mid = 0.5 * (lo + hi)
        if _radius(sc, cfg, mid) >= 1.0:
            hi = mid
        else:
            lo = mid
    return hi


def margins(
    sc: Scenario, cfg: FirmwareConfig, *, delay_cap: float | None = None, delay: bool = True
) -> Margins:
    """Jitter margin and delay margin of the firmware's sampled loop (``cfg`` = quantize(sc)).

    ``delay_cap`` bounds the delay-margin search [s] (default: 2000 loop periods: the one-period
    map grows by one state per period of extra delay); ``delay=False`` skips that search (the
    delay margin is then nan). A loop whose analysed state exceeds :data:`MAX_STATES` (a long
    delay line) gets both margins nan, with the reason in ``note``."""
    if sc.kind != "closed_loop" or sc.controller is None or sc.controller.kind == "none":
        raise ScenarioError("controller", "a closed-loop scenario with a controller")
    ts = 1.0 / sc.loop.rate
    cap = delay_cap if delay_cap is not None else 2000 * ts
    with single_thread_blas():
        loop = firmware_loop(sc, cfg)
        e, _, cz, _ = _jitter_channels(sc, loop)
        size = int(_reduce(loop.Phi, e, cz).size)
        if size > MAX_STATES:
            return Margins(math.nan, math.nan, math.nan, math.nan, 0, True, cap, ts,
                           note=f"not computed: the analysed loop has {size} states (its delay "
                           f"line), beyond the dense analysis's {MAX_STATES}")
        gamma, omega, stable = loop_gain(sc, loop)
        jit, pend = jitter_margin(gamma, ts) if stable else (0.0, 0)
        if not stable:
            return Margins(0.0, 0.0, gamma, omega, 0, False, cap, ts)
        dm = delay_margin(sc, cfg, min(jit, cap), cap) if delay else math.nan
    return Margins(jit, dm, gamma, omega, pend, True, cap, ts)
