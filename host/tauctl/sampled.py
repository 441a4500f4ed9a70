"""Exact spectrum of the sampled-data closed loop (the firmware at the scenario's loop rate).

The loop is linear in its linear regime, so one control period maps the whole loop state
X_k -> X_{k+1} = Phi X_k exactly, with X_k holding

- the plant state x(t_k) (the linearised plant of :func:`tauctl.models.linear_plant`);
- the sampled measurements still travelling through the sensing transport delay;
- the commands still waiting for the actuator (computation delay and actuation transport delay);
- every controller register: the delay lines (integer numbers of samples), the previous position
  of the velocity estimator and its filter state, the PID integrator and derivative filter.

Timeline of period k (the simulator's, sim/sim_runner.h): the controller samples the coordinates
q(t_k - tau_s) (rates from position differences, as tau_vel does, or sampled directly with
``sensor.velocity = "exact"``), computes u_k, and u_k is applied as a zero-order hold from
t_k + d Ts + tau_a (d = 1 with the one-period computation delay) until the next command. Sensing
and actuation delays need not be multiples of Ts: the period is split at the switching and
sampling instants and each piece is integrated exactly (matrix exponential of [[A, B], [0, 0]]).

The controller is the firmware's sampled law (firmware/include/tau/tau_*.h):

- pd          p[k] = -kp q_c[k] - kd v_c[k];  u[k] = p[k - N]
- pr          u[k] = -kp x1[k] + kr x1[k - N] - a1 x3[k] - a2 x4[k] on the measured state
- fblin_pr    the same law on z = T x (Eqs. 35-39), V = (u - Lf4) / b (Eq. 40, linearised)
- fblin_fs    u = -beta . z, V = (u - Lf4) / b
- pid_tdf     u*[k] = -(kp + K0) a[k] - (kd/Ts) df[k] + K0 a[k - N] + I[k],
              I[k+1] = I[k] - ki Ts a[k], d[k] = y[k] - y[k-1],
              df[k] = df[k-1] + beta (d[k] - df[k-1])
- receptance  u[k] = (f . v)[k - Nf] + (g . q)[k - Ng]

What the firmware runs comes from the quantizer: :func:`sampled_spectrum`, :func:`predict` and
:func:`linear_settling` take the scenario and its :class:`~tauctl.quantize.FirmwareConfig` (the
quantized gains in physical units, ``velocity_beta``, ``d_beta``, and the integer delays the
delay lines hold). The lower-level :func:`sampled_loop` takes explicit ``gains`` (same names and
units as the scenario's [controller] fields) and ``delays`` (integer samples keyed by the delay
field: ``tau``, ``T``, ``tau_f``, ``tau_g``) for analyses that vary them; there, integer delays
default to N = ceil(tau * rate) and gains to the scenario's design values.

Eigenvalues z of Phi map to s = ln(z) / Ts (principal branch). They are computed block by block
on the strongly connected components of Phi's dependency graph, so that a pure feed-forward
shift register contributes exact zeros (reported as ``deadbeat``) instead of a numerically
perturbed ring of radius eps^(1/N). Eigenvalues that are indistinguishable at working precision
(distance below their condition-number error bound) are reported as one root with multiplicity.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from . import budget
from .errors import ModelError, ScenarioError
from .models import LinearPlant, fblin_coordinates, linear_plant
from .numerics import single_thread_blas
from .quantize import FirmwareConfig
from .scenario import Scenario
from .spectrum import Root
from .zroots import eigenvalues_with_bounds, group_close, roots_outside
from .zroots import reduce as reduce_map

__all__ = [
    "SampledLoop",
    "SampledSpectrum",
    "Prediction",
    "sampled_loop",
    "firmware_loop",
    "sampled_spectrum",
    "loop_spectrum",
    "integer_delay",
    "predict",
    "predict_loop",
    "reference",
    "setpoint_map",
    "linear_settling",
]

_EPS = np.finfo(float).eps


def integer_delay(tau: float, rate: float) -> int:
    """ceil(tau * rate) samples, with exact multiples kept (relative tolerance 1e-9)."""
    x = tau * rate
    return int(math.ceil(x - 1e-9 * max(1.0, x)))


@dataclass(frozen=True, eq=False)
class SampledLoop:
    """X_{k+1} = Phi X_k: the sampled closed loop over one period.

    Attributes
    ----------
    P : scipy.sparse.csr_array (m, m)
        The one-period map, sparse: the delay lines are shift registers (a single 1 per row),
        so it has O(m) entries whatever the lines' lengths. :attr:`Phi` is the same as a dense
        array (refused above the memory budget).
    Ts : float
        Loop period [s].
    labels : tuple of str
        Name of each entry of X (plant states first).
    n_plant : int
        The plant state is X[:n_plant].
    delays : dict
        Integer delays used [samples].
    gains : dict
        Gain values used (physical units).
    Gamma : ndarray (m, 5)
        Reference input, X_{k+1} = Phi X_k + Gamma rho_k + c, with rho_k = (r, r', r'', r''',
        r'''') at t_k exactly as sim_reference_eval gives it to the simulator's board side,
        which turns it into the firmware setpoint s_k = setpoint @ rho_k.
    c : ndarray (m,)
        Constant input: 0 except for a plant linearised about a moving operating point (the
        motion stage sliding at the ramp velocity V: x' = A x + B u + e with the constant
        e = x*' - A x* - B u* of the steady slide x* = (V t, V, z_s), u* = g(V) + sigma2 V).
        X holds absolute values either way.
    Cu, Du : ndarray (m,), (5,)
        The command computed at tick k: u_k = Cu . X_k + Du . rho_k.
    x0 : ndarray (m,)
        X_0 as the simulator and the firmware start (see :func:`predict`).
    setpoint : ndarray (5, 5)
        s_k = setpoint @ rho_k, the setpoint in physical units (tau_loop.h: PD/PID (r, r'),
        PR/receptance the reference state (pos0*, vel0*, pos1*, vel1*), FBLIN z* and h*'''').
    blocks : dict
        name -> (offset, length) of each block of X.
    """

    P: object
    Ts: float
    labels: tuple[str, ...]
    n_plant: int
    delays: dict = field(default_factory=dict)
    gains: dict = field(default_factory=dict)
    Gamma: np.ndarray | None = None
    c: np.ndarray | None = None
    Cu: np.ndarray | None = None
    Du: np.ndarray | None = None
    x0: np.ndarray | None = None
    setpoint: np.ndarray | None = None
    blocks: dict = field(default_factory=dict)

    @property
    def size(self) -> int:
        """Dimension m of the loop state X."""
        return int(self.P.shape[0])

    @property
    def Phi(self) -> np.ndarray:
        """The one-period map as a dense (m, m) array."""
        m = self.size
        param, got = _size_param(self)
        budget.check(param, budget.array_bytes(m, m), got=got, what=f"a dense {m} x {m} map")
        return self.P.toarray()


def _size_param(loop: SampledLoop) -> tuple[str, str]:
    """The input that sets the size of the loop state (the longest delay line, else the rate),
    and its value as the user gave it, for memory-budget errors."""
    rate = 1.0 / loop.Ts
    if loop.delays:
        key = max(loop.delays, key=lambda k: loop.delays[k])
        nd = int(loop.delays[key])
        return (
            f"controller.{key}",
            f"{nd * loop.Ts:g} s ({nd} samples at {rate:g} Hz, a loop state of {loop.size})",
        )
    return "loop.rate", f"{rate:g} Hz (a loop state of {loop.size})"


@dataclass(frozen=True)
class SampledSpectrum:
    """Roots s = ln(z)/Ts of the sampled loop, sorted by descending real part.

    Attributes
    ----------
    roots : tuple of Root
        ``residual`` is the backward error ||(Phi - z I) v|| / (||Phi|| ||v||) of the computed
        eigenpair (on the balanced diagonal block of Phi that holds it).
    z : tuple of complex
        The same roots as eigenvalues of Phi.
    deadbeat : int
        Eigenvalues 0 (feed-forward shift registers, redundant registers; s = -inf), counted
        exactly from the block structure or as |z| <= 1e-10 (Re s < -23/Ts). Dense method only
        (0 for the structured one).
    size : int
        Dimension of Phi (for the dense method, the finite eigenproblem solved completely).
    Ts : float
    method : str
        ``"dense"`` (every eigenvalue of Phi) or ``"structured"`` (the roots right of a line,
        :mod:`tauctl.zroots`).
    certificate : dict
        Structured method: ``min_re`` (the line, |z| = e^{min_re Ts}), ``count`` (eigenvalues of
        Phi outside that circle by the argument principle), ``found``, ``ok``, ``evaluations``,
        ``reduced`` (the size of T(z)), ``copies``, ``note``.
    """

    roots: tuple[Root, ...]
    z: tuple[complex, ...]
    deadbeat: int
    size: int
    Ts: float
    method: str = "dense"
    certificate: dict = field(default_factory=dict)

    @property
    def abscissa(self) -> float:
        return self.roots[0].re if self.roots else float("-inf")

    @property
    def stable(self) -> bool:
        """All |z| < 1 (structured: no root right of a line at or left of Re s = 0, and the
        count closed)."""
        if self.method == "dense":
            return all(abs(z) < 1.0 for z in self.z)
        c = self.certificate
        return bool(c.get("ok")) and c.get("min_re", 1.0) <= 0.0 and self.abscissa < 0.0

    def as_dict(self) -> dict:
        if self.method == "dense":
            cert = {
                "method": "eigenvalues of the one-period map",
                "size": self.size,
                "deadbeat": self.deadbeat,
                "complete": True,
                "Ts": self.Ts,
            }
        else:
            cert = {
                "method": "argument principle on |z| = exp(min_re Ts) (structured)",
                "size": self.size,
                "Ts": self.Ts,
                **self.certificate,
            }
        return {
            "roots": [
                dict(r.as_dict(), z_abs=abs(z), z_arg=float(np.angle(z)))
                for r, z in zip(self.roots, self.z, strict=True)
            ],
            "certificate": cert,
        }


# ----------------------------------------------------------------------------- ZOH pieces
def _zoh(a: np.ndarray, b: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    import scipy.linalg

    n, m = a.shape[0], b.shape[1]
    big = np.zeros((n + m, n + m))
    big[:n, :n] = a
    big[:n, n:] = b
    e = scipy.linalg.expm(big * h)
    return e[:n, :n], e[:n, n:]


class _State:
    """Named blocks of the loop state and a linear step written as plain numpy code."""

    def __init__(self) -> None:
        self.blocks: dict[str, tuple[int, int]] = {}
        self.shift: dict[str, int] = {}
        self.labels: list[str] = []
        self.size = 0

    def block(self, name: str, n: int, labels: list[str] | None = None, shift: int = 0) -> None:
        """Register a block of n entries; ``shift`` > 0 marks a shift register that moves its
        entries down by that stride each period and is read only in its last 2 strides."""
        self.blocks[name] = (self.size, n)
        if shift:
            self.shift[name] = shift
        self.labels.extend(labels or [f"{name}[{i}]" for i in range(n)])
        self.size += n

    def get(self, x: np.ndarray, name: str) -> np.ndarray:
        o, n = self.blocks[name]
        return x[o : o + n]

    def put(self, x: np.ndarray, name: str, v: np.ndarray) -> None:
        o, n = self.blocks[name]
        x[o : o + n] = v


def sampled_loop(
    sc: Scenario,
    gains: Mapping[str, object] | None = None,
    delays: Mapping[str, int] | None = None,
) -> SampledLoop:
    """Build Phi for the scenario's sampled closed loop (see the module docstring)."""
    if sc.kind == "dde":
        raise ScenarioError(
            "system",
            "a closed-loop scenario for the sampled model (a bare DDE "
            "has no plant, controller or loop rate)",
        )
    plant = linear_plant(sc)
    ts_ = sc.loop.period
    rate = sc.loop.rate
    ctrl = sc.controller
    kind = ctrl.kind
    g = dict(ctrl.params)
    gains = dict(gains or {})
    for key, val in gains.items():
        if key in ("velocity_beta", "d_beta"):
            continue
        if key not in g:
            raise ScenarioError(
                f"gains.{key}", f"a gain of the {kind} controller ({', '.join(sorted(g))})"
            )
        g[key] = val
    vbeta = float(gains.get("velocity_beta", sc.sensor.velocity_beta))
    dly_fields = {
        "pd": ("tau",),
        "pr": ("tau",),
        "fblin_pr": ("tau",),
        "pid_tdf": ("T",),
        "receptance": ("tau_f", "tau_g"),
    }.get(kind, ())
    nd: dict[str, int] = {}
    for key in dly_fields:
        nd[key] = integer_delay(g[key], rate)
    for key, val in (delays or {}).items():
        if key not in dly_fields:
            raise ScenarioError(
                f"delays.{key}",
                f"a delay of the {kind} controller ({', '.join(dly_fields) or 'none'})",
            )
        if isinstance(val, bool) or int(val) != val or val < 0:
            raise ScenarioError(f"delays.{key}", "an integer number of samples >= 0", val)
        nd[key] = int(val)

    n, nq = plant.n, plant.nq
    # ---- timing: actuation offset D = (l + theta) Ts, sensing tau_s = (m + phi) Ts
    dtot = (ts_ if sc.loop.computation_delay else 0.0) + sc.actuator.delay
    la, tha = _split(dtot / ts_)
    ms, phs = _split(sc.sensor.delay / ts_)

    st = _State()
    st.block("x", n, list(plant.state_labels))
    # Sampled (q, q') travelling through the sensing delay. With phi = 0 the sample of t_k is
    # C x_k (no state) and the block holds the m older ones; with phi > 0 it holds w_k .. w_{k-m},
    # w_k = C x(t_k - phi Ts) having been taken inside the previous period.
    nw = ms if phs == 0 else ms + 1
    if nw:
        st.block("w", 2 * nq * nw, None, shift=2 * nq)
    nu = la + (1 if tha > 0 else 0)  # u_{k-1} .. u_{k-l-1} (the last only when theta > 0)
    if nu:
        st.block("u", nu, [f"u[k-{i + 1}]" for i in range(nu)], shift=1)
    diff = sc.sensor.velocity == "difference"
    if diff:
        st.block("qprev", nq, [f"q{i}[k-1]" for i in range(nq)])
        st.block("vfilt", nq, [f"v{i}[k-1]" for i in range(nq)])
    smap = setpoint_map(sc, plant)
    law = _law(kind, g, nd, plant, ts_, gains, st)
    e_aff = _affine_term(sc, plant)

    # ---- plant propagation pieces over one period: input switches at tha*Ts, the next sample
    # is taken at (1 - phs)*Ts into the period. Inputs: u and the constant 1 (affine term).
    cuts = sorted({0.0, tha, (1.0 - phs) if phs > 0 else 1.0, 1.0})
    pieces = [(a, b) for a, b in zip(cuts, cuts[1:], strict=False) if b > a]
    b_aug = np.hstack([plant.B, e_aff[:, None]])
    prop = [(a, b) + _zoh(plant.A, b_aug, (b - a) * ts_) for a, b in pieces]
    ycap = np.vstack([plant.Cq, plant.Cv])
    wlen = 2 * nq

    def step(xv: np.ndarray, rho: np.ndarray, one: float) -> tuple[np.ndarray, float]:
        out = np.zeros_like(xv)
        x = st.get(xv, "x")
        w = st.get(xv, "w").reshape(nw, wlen) if nw else np.zeros((0, wlen))
        ub = st.get(xv, "u") if nu else np.zeros(0)
        if phs == 0:
            now = ycap @ x
            meas = now if ms == 0 else w[ms - 1]  # sample taken at t_k - tau_s
        else:
            meas = w[ms]
        q = meas[:nq]
        if diff:
            qprev = st.get(xv, "qprev")
            vprev = st.get(xv, "vfilt")
            v = vprev + vbeta * ((q - qprev) / ts_ - vprev)
            st.put(out, "qprev", q)
            st.put(out, "vfilt", v)
        else:
            v = meas[nq:]
        u = law(xv, out, q, v, smap @ rho)
        # inputs during [t_k, t_{k+1}): u_{k-l-1} before theta Ts, u_{k-l} after
        hist = np.concatenate([[u], ub])  # u_k, u_{k-1}, ...
        u_after = hist[la]
        u_before = hist[la + 1] if tha > 0 else u_after
        xc = x.copy()
        wnext = None
        for a, b, phi, gam in prop:
            uin = u_before if a < tha else u_after
            xc = phi @ xc + gam[:, 0] * uin + gam[:, 1] * one
            if phs > 0 and abs(b - (1.0 - phs)) < 1e-15:
                wnext = ycap @ xc
        st.put(out, "x", xc)
        if nw:
            head = now if phs == 0 else wnext
            st.put(out, "w", np.vstack([head[None, :], w[:-1]]).reshape(-1))
        if nu:
            st.put(out, "u", hist[:nu])
        return out, float(u)

    phi_mat, cu, gam_mat, du, c_vec = _one_period_map(step, st)
    x0 = _initial_state(sc, plant, st)
    used_gains = {k: v for k, v in g.items() if k not in ("channel", "saturation", "anti_windup")}
    used_gains["velocity_beta"] = vbeta
    return SampledLoop(
        phi_mat,
        ts_,
        tuple(st.labels),
        n,
        nd,
        used_gains,
        Gamma=gam_mat,
        c=c_vec,
        Cu=cu,
        Du=du,
        x0=x0,
        setpoint=smap,
        blocks=dict(st.blocks),
    )


def _one_period_map(step, st: _State):
    """(P sparse, Cu, Gamma, Du, c) of the linear ``step`` by applying it to unit vectors.

    A shift register's interior entries only move down (X[j] -> X[j + stride]), so only its
    first stride and last two strides are applied; the rest of P is filled in structurally and
    the whole is checked against ``step`` on two random states (else every column is applied).
    Cost O((core + lines) m) instead of O(m^2).
    """
    import scipy.sparse

    m = st.size
    probe = np.ones(m, dtype=bool)
    shifts = []
    for name, (o, n) in st.blocks.items():
        t = st.shift.get(name, 0)
        if t and n > 4 * t:
            lo, hi = o + t, o + n - 2 * t
            probe[lo:hi] = False
            shifts.append((lo, hi, t))

    def build(cols: np.ndarray):
        rows_l, cols_l, vals_l = [], [], []
        cu = np.zeros(m)
        e = np.zeros(m)
        zr = np.zeros(5)
        for j in cols:
            e[j] = 1.0
            out, cu[j] = step(e, zr, 0.0)
            e[j] = 0.0
            nz = np.flatnonzero(out)
            rows_l.append(nz)
            cols_l.append(np.full(nz.size, j))
            vals_l.append(out[nz])
        return rows_l, cols_l, vals_l, cu

    rows_l, cols_l, vals_l, cu = build(np.flatnonzero(probe))
    for lo, hi, t in shifts:
        j = np.arange(lo, hi)
        rows_l.append(j + t)
        cols_l.append(j)
        vals_l.append(np.ones(j.size))
    gam = np.zeros((m, 5))
    du = np.zeros(5)
    zx = np.zeros(m)
    for i in range(5):
        gam[:, i], du[i] = step(zx, np.eye(5)[i], 0.0)
    c_vec, _ = step(zx, np.zeros(5), 1.0)

    def assemble():
        r = np.concatenate(rows_l) if rows_l else np.zeros(0, int)
        c = np.concatenate(cols_l) if cols_l else np.zeros(0, int)
        v = np.concatenate(vals_l) if vals_l else np.zeros(0)
        return scipy.sparse.csr_array((v, (r, c)), shape=(m, m))

    pm = assemble()
    if shifts:
        rng = np.random.default_rng(12345)
        for _ in range(2):
            x, rho = rng.standard_normal(m), rng.standard_normal(5)
            ref, uref = step(x, rho, 1.0)
            got = pm @ x + gam @ rho + c_vec
            tol = 1e-12 * (1.0 + np.max(np.abs(ref)) + abs(pm).sum(axis=1).max())
            if np.max(np.abs(got - ref)) > tol or abs(cu @ x + du @ rho - uref) > tol * (
                1.0 + abs(uref)
            ):
                rows_l, cols_l, vals_l, cu = build(np.arange(m))  # not a pure shift: apply all
                pm = assemble()
                break
    return pm, cu, gam, du, c_vec


_TRACKS_BOTH = ("two_mass", "two_link_arm")  # both coordinates follow r (simulate._loop_config)


def setpoint_map(sc: Scenario, plant: LinearPlant) -> np.ndarray:
    """S (5 x 5): the firmware setpoint s = S rho in physical units, as the simulator's board side
    fills it from rho = (r, r', r'', r''', r'''') (simulate._loop_config, tausim_fw.c)."""
    kind = sc.controller.kind
    s = np.zeros((5, 5))
    if kind in ("pd", "pid_tdf"):
        s[0, 0] = s[1, 1] = 1.0
    elif kind in ("pr", "receptance"):
        s[0, 0] = s[1, 1] = 1.0
        if plant.model in _TRACKS_BOTH:
            s[2, 0] = s[3, 1] = 1.0
    elif kind in ("fblin_pr", "fblin_fs"):
        s = np.eye(5)
    return s


def _affine_term(sc: Scenario, plant: LinearPlant) -> np.ndarray:
    """e of x' = A x + B u + e: the constant that makes the linearisation about a moving
    operating point exact at it (motion stage at steady sliding V > 0: x* = (V t, V, z_s),
    u* = g + sigma2 V, e = x*' - A x* - B u*); 0 otherwise."""
    e = np.zeros(plant.n)
    op = plant.operating_point
    if plant.model == "motion_stage" and op.get("V", 0.0) > 0.0:
        v = op["V"]
        xs = np.array([0.0, v, op["z_s"]])
        us = op["g"] + sc.plant.params["sigma2"] * v
        e = np.array([v, 0.0, 0.0]) - plant.A @ xs - plant.B[:, 0] * us
    return e


def _initial_state(sc: Scenario, plant: LinearPlant, st: _State) -> np.ndarray:
    """X_0 as sim_runner.c and the firmware start (see :func:`predict`)."""
    nq = plant.nq
    q0 = np.zeros(nq)
    qd0 = np.zeros(nq)
    q0[: len(sc.initial.q)] = sc.initial.q
    qd0[: len(sc.initial.qd)] = sc.initial.qd
    x0 = np.zeros(st.size)
    xp = plant.Cq.T @ q0 + plant.Cv.T @ qd0  # other states (the bristle z) start at 0
    st.put(x0, "x", xp)
    y0 = np.concatenate([q0, qd0])
    if "w" in st.blocks:  # the sensed history before t = 0 is the initial state
        nwb = st.blocks["w"][1] // (2 * nq)
        st.put(x0, "w", np.tile(y0, nwb))
    # commands not issued yet: 0 (the actuator holds 0 until the first command takes effect)
    if "qprev" in st.blocks:  # tau_vel primes on its first count: rate 0 at k = 0
        st.put(x0, "qprev", q0)
    if "yprev" in st.blocks:  # tau_pid_tdf's first step after reset has d = 0
        st.put(x0, "yprev", q0[sc.controller["channel"] : sc.controller["channel"] + 1])
    # delay lines (pre-fill 0: tau_*_reset), integrator, derivative filter, v filter: 0
    return x0


def _split(x: float) -> tuple[int, float]:
    """x = l + theta with integer l >= 0 and theta in [0, 1) (theta < 1e-9 counts as 0)."""
    lo = math.floor(x + 1e-9)
    th = x - lo
    if th < 1e-9:
        th = 0.0
    return int(lo), float(th)


def _line(st: _State, name: str, length: int) -> None:
    if length > 0:
        st.block(name, length, [f"{name}[k-{i + 1}]" for i in range(length)], shift=1)


def _delayed(st: _State, xv, out, name: str, length: int, value: float) -> float:
    """Push value into the delay line `name`, return the value `length` samples old."""
    if length == 0:
        return value
    line = st.get(xv, name)
    st.put(out, name, np.concatenate([[value], line[:-1]]))
    return float(line[-1])


def _law(kind: str, g: dict, nd: dict, plant: LinearPlant, ts_: float, gains: Mapping, st: _State):
    """Register the controller's blocks and return u = law(xv, out, q, v, s) (s: the firmware
    setpoint in physical units, tau_loop.h)."""
    pq, pv = plant.Cq.T, plant.Cv.T  # measured state estimate x^ = Pq q + Pv v
    nq = plant.nq

    def ref_coords(s):
        """The reference state (pos0*, vel0*, pos1*, vel1*) as per-coordinate (q*, q'*)."""
        rq, rv = np.zeros(nq), np.zeros(nq)
        rq[0], rv[0] = s[0], s[1]
        if nq > 1:
            rq[1], rv[1] = s[2], s[3]
        return rq, rv

    if kind == "pd":
        nn = nd["tau"]
        _line(st, "p", nn)
        c = g["channel"]

        def pd(xv, out, q, v, s):
            p = -g["kp"] * (q[c] - s[0]) - g["kd"] * (v[c] - s[1])
            return _delayed(st, xv, out, "p", nn, p)

        return pd
    if kind in ("pr", "fblin_pr", "fblin_fs"):
        if kind != "pr":
            t, lvec, bf = fblin_coordinates(plant)
        nn = nd.get("tau", 0)
        _line(st, "z1", nn if kind != "fblin_fs" else 0)

        def pr(xv, out, q, v, s):
            xh = pq @ q + pv @ v
            if kind == "pr":  # error x - x* on the reference state
                rq, rv = ref_coords(s)
                z = xh - (pq @ rq + pv @ rv)
            else:  # e_z = z - z*
                z = t @ xh - s[:4]
            if kind == "fblin_fs":
                law = -float(np.dot(np.asarray(g["beta"], float), z))
            else:
                old = _delayed(st, xv, out, "z1", nn, float(z[0]))
                law = -g["kp"] * z[0] + g["kr"] * old - g["alpha1"] * z[2] - g["alpha2"] * z[3]
            if kind == "pr":
                return law
            return (law + s[4] - float(lvec @ xh)) / bf  # Eq. 40 with the feed-forward h*(4)

        if kind == "pr" and plant.n < 4:
            raise ModelError("controller.kind: pr needs a plant with at least 4 states")
        return pr
    if kind == "pid_tdf":
        nn = nd["T"]
        _line(st, "alpha", nn)
        st.block("yprev", 1, ["y[k-1]"])
        st.block("df", 1, ["df[k-1]"])
        st.block("I", 1, ["I[k]"])
        c = g["channel"]
        if "d_beta" in gains:
            dbeta = float(gains["d_beta"])
        elif g["d_filter_hz"] > 0:
            dbeta = 1.0 - math.exp(-2.0 * math.pi * g["d_filter_hz"] * ts_)
        else:
            dbeta = 1.0
        kd_s, ki_s = g["kd"] / ts_, g["ki"] * ts_

        def pid(xv, out, q, v, s):
            y = q[c]
            a = y - s[0]  # alpha = y - r; the derivative acts on the measurement
            d = y - st.get(xv, "yprev")[0]
            df = st.get(xv, "df")[0] + dbeta * (d - st.get(xv, "df")[0])
            integ = st.get(xv, "I")[0]
            old = _delayed(st, xv, out, "alpha", nn, a)
            u = -(g["kp"] + g["K0"]) * a - kd_s * df + g["K0"] * old + integ
            st.put(out, "yprev", np.array([y]))
            st.put(out, "df", np.array([df]))
            st.put(out, "I", np.array([integ - ki_s * a]))
            return u

        return pid
    if kind == "receptance":
        nf, ng = nd["tau_f"], nd["tau_g"]
        f = np.asarray(g["f"], float)
        gg = np.asarray(g["g"], float)
        _line(st, "fv", nf if np.any(f) else 0)
        _line(st, "gq", ng if np.any(gg) else 0)

        def rec(xv, out, q, v, s):
            rq, rv = ref_coords(s)
            a = _delayed(st, xv, out, "fv", nf if np.any(f) else 0, float(f @ (v - rv)))
            b = _delayed(st, xv, out, "gq", ng if np.any(gg) else 0, float(gg @ (q - rq)))
            return a + b

        return rec
    if kind == "none":
        return lambda xv, out, q, v, s: 0.0
    raise ScenarioError("controller.kind", "a known controller", kind)  # pragma: no cover


# ----------------------------------------------------------------------------- eigenvalues
def _scc_blocks(a: np.ndarray) -> list[list[int]]:
    """Strongly connected components of the graph i -> j for a[j, i] != 0 (Tarjan, iterative)."""
    n = a.shape[0]
    adj = [np.flatnonzero(a[:, i]).tolist() for i in range(n)]
    index = [-1] * n
    low = [0] * n
    on = [False] * n
    stack: list[int] = []
    comps: list[list[int]] = []
    counter = 0
    for root in range(n):
        if index[root] != -1:
            continue
        work = [(root, 0)]
        while work:
            v, i = work.pop()
            if i == 0:
                index[v] = low[v] = counter
                counter += 1
                stack.append(v)
                on[v] = True
            recurse = False
            for k in range(i, len(adj[v])):
                w = adj[v][k]
                if index[w] == -1:
                    work.append((v, k + 1))
                    work.append((w, 0))
                    recurse = True
                    break
                if on[w]:
                    low[v] = min(low[v], index[w])
            if recurse:
                continue
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on[w] = False
                    comp.append(w)
                    if w == v:
                        break
                comps.append(comp)
            if work:
                u = work[-1][0]
                low[u] = min(low[u], low[v])
    return comps


def firmware_loop(sc: Scenario, cfg: FirmwareConfig) -> SampledLoop:
    """The sampled loop the firmware runs: ``sc`` with the quantized gains and integer delays of
    ``cfg`` (:func:`tauctl.quantize.quantize` of ``sc``)."""
    if sc.kind != "closed_loop" or sc.controller is None:
        raise ScenarioError("system", "a closed-loop scenario for the sampled model")
    if cfg.controller != sc.controller.kind:
        raise ScenarioError("cfg.controller", f"{sc.controller.kind!r}", cfg.controller)
    if not math.isclose(cfg.rate_hz, sc.loop.rate, rel_tol=1e-12):
        raise ScenarioError(
            "cfg.rate_hz", f"the scenario's loop rate {sc.loop.rate:g} Hz", cfg.rate_hz
        )
    return sampled_loop(sc, cfg.physical_gains(), cfg.delay_samples())


def sampled_spectrum(
    sc: Scenario,
    cfg: FirmwareConfig,
    *,
    min_re: float | None = None,
    count: int | None = None,
    method: str = "auto",
    memory_budget: object = None,
) -> SampledSpectrum:
    """Roots of the firmware's sampled loop as s = ln(z)/Ts, rightmost first.

    Parameters
    ----------
    sc : Scenario
    cfg : FirmwareConfig
        :func:`tauctl.quantize.quantize` of ``sc``: the gains and delays the firmware runs.
    min_re : float, optional
        Keep roots with Re s >= min_re [1/s].
    count : int, optional
        Keep the rightmost roots until their multiplicities add up to count (pairs not cut).
    method, memory_budget
        See :func:`loop_spectrum` (the dense eigenproblem up to a loop state of DENSE_MAX, the
        structured, certified one beyond: delay lines of up to 65 535 samples).
    """
    return loop_spectrum(
        firmware_loop(sc, cfg),
        min_re=min_re,
        count=count,
        method=method,
        memory_budget=memory_budget,
    )


#: Loops up to this size are solved as one dense eigenproblem by default (method "auto");
#: beyond it the structured method, with the dense one as the fallback up to DENSE_FALLBACK
#: should its count not close.
DENSE_MAX = 250
DENSE_FALLBACK = 2500


def loop_spectrum(
    loop: SampledLoop,
    *,
    min_re: float | None = None,
    count: int | None = None,
    method: str = "auto",
    memory_budget: object = None,
) -> SampledSpectrum:
    """Roots of a sampled loop (:func:`sampled_loop`, :func:`firmware_loop`), as
    :func:`sampled_spectrum`.

    Parameters
    ----------
    method : {"auto", "dense", "structured"}
        ``dense``: every eigenvalue of Phi (an m x m eigenproblem, m = loop size); without
        min_re and count, all of them. ``structured``: the roots right of a line through the
        delay lines' structure (:mod:`tauctl.zroots`), certified by the argument principle;
        without min_re and count, the 10 rightmost. ``auto``: dense up to m = DENSE_MAX,
        structured beyond (dense again, when it fits, if the structured count does not close).
    memory_budget : int or str, optional
        :mod:`tauctl.budget`; a problem that would not fit is refused before it starts.
    """
    if method not in ("auto", "dense", "structured"):
        raise ModelError(f"method: expected auto, dense or structured, got {method!r}")
    if count is not None and (int(count) != count or count < 1):
        raise ModelError(f"count: expected an integer >= 1, got {count!r}")
    if min_re is not None and not np.isfinite(min_re):
        raise ModelError(f"min_re: expected a finite number, got {min_re!r}")
    m = loop.size
    auto = method == "auto"
    if auto:
        method = "dense" if m <= DENSE_MAX else "structured"
    param, got = _size_param(loop)
    if method == "dense":
        budget.check(
            param,
            budget.dense_eig_bytes(m),
            got=got,
            what=f"a dense {m} x {m} eigenproblem",
            budget=memory_budget,
        )
    else:
        nd = max(loop.delays.values(), default=0)
        # circle samples (phase continuation, ~64 per delay sample), the branch seeds and the
        # batches of small matrices, plus the sparse map itself
        need = 48 * (64 * (nd + 64) + 200_000) + 64 * 1024**2 + 64 * loop.P.nnz
        budget.check(param, need, got=got, what="a structured spectrum", budget=memory_budget)
    with single_thread_blas():
        if method == "dense":
            return _sampled_spectrum(loop, min_re, count)
        spec = _structured_spectrum(loop, min_re, count)
        fits = budget.dense_eig_bytes(m) <= budget.resolve(memory_budget)
        if auto and not spec.certificate["ok"] and m <= DENSE_FALLBACK and fits:
            return _sampled_spectrum(loop, min_re, count)
        return spec


def _structured_spectrum(loop: SampledLoop, min_re: float | None, count: int | None):
    zr = roots_outside(loop.P, loop.Ts, min_re=min_re, count=count)
    roots = [
        Root(r.s, r.multiplicity, r.residual, r.residual, r.confirmed, r.radius) for r in zr.roots
    ]
    if count is not None and min_re is None:
        roots = _first_count(roots, int(count))
    z = tuple(complex(np.exp(r.value * loop.Ts)) for r in roots)
    cert = {
        "min_re": zr.min_re,
        "count": zr.count,
        "found": zr.found,
        "ok": zr.ok,
        "evaluations": zr.evaluations,
        "blocks": zr.blocks,
        "reduced": zr.reduced,
        "copies": zr.copies,
        "note": zr.note,
    }
    return SampledSpectrum(tuple(roots), z, 0, loop.size, loop.Ts, "structured", cert)


def _first_count(roots: list[Root], count: int) -> list[Root]:
    """The rightmost roots until their multiplicities add up to count (pairs not cut)."""
    kept: list[Root] = []
    total = 0
    for r in roots:
        if total >= count and not (
            kept
            and kept[-1].im != 0
            and abs(r.value - kept[-1].value.conjugate()) <= 1e-9 * abs(r.value)
        ):
            break
        kept.append(r)
        total += r.multiplicity
    return kept


def _sampled_spectrum(loop: SampledLoop, min_re: float | None, count: int | None):
    a = loop.Phi
    zs: list[complex] = []
    bounds: list[float] = []
    resid: list[float] = []
    deadbeat = 0
    for comp in _scc_blocks(a):
        sub = a[np.ix_(comp, comp)]
        if len(comp) == 1 and sub[0, 0] == 0.0:
            deadbeat += 1
            continue
        w, b, r = eigenvalues_with_bounds(sub)
        zs.extend(w.tolist())
        bounds.extend(b.tolist())
        resid.extend(r.tolist())
    z = np.array(zs, dtype=complex)
    bnd = np.array(bounds)
    res_arr = np.array(resid)
    roots: list[tuple[Root, complex]] = []
    for grp in group_close(z, bnd):
        zm = complex(np.mean(z[grp]))
        if abs(zm.imag) <= 1e-14 * max(abs(zm), 1e-300) * len(grp):
            zm = complex(zm.real, 0.0)
        if abs(zm) <= 1e-10:
            # exact zeros computed as rounding-level values (s < -23 / Ts): deadbeat
            deadbeat += len(grp)
            continue
        s = complex(np.log(zm)) / loop.Ts
        res = float(np.max(res_arr[grp]))
        spread = float(np.max(np.abs(z[grp] - zm)))
        roots.append((Root(s, len(grp), res, res, True, 0.0, spread / (abs(zm) * loop.Ts)), zm))
    roots.sort(key=lambda rz: (-rz[0].re, -rz[0].im))
    if min_re is not None:
        roots = [rz for rz in roots if rz[0].re >= min_re]
    if count is not None:
        kept, total = [], 0
        for rz in roots:
            if total >= count and not (
                kept
                and kept[-1][0].im != 0
                and abs(rz[0].value - kept[-1][0].value.conjugate()) <= 1e-9 * abs(rz[0].value)
            ):
                break
            kept.append(rz)
            total += rz[0].multiplicity
        roots = kept
    return SampledSpectrum(
        tuple(r for r, _ in roots), tuple(zz for _, zz in roots), deadbeat, a.shape[0], loop.Ts
    )


# ----------------------------------------------------------------------------- time response
@dataclass(frozen=True, eq=False)
class Prediction:
    """The sampled linear model's time response at the control ticks t_k = k Ts.

    Attributes
    ----------
    t : ndarray (N,)
        t_k [s] (k = 0 .. N-1, N = round(duration rate), as sim_run_periods).
    x : ndarray (N, n_plant)
        Plant state at t_k, in the order and units of :class:`tauctl.simulate.SimResult`'s state
        columns (``labels`` names them).
    u : ndarray (N,)
        The command computed at tick k (the ``u_cmd`` column) [N, N m or V].
    ref : ndarray (N,)
        r(t_k) (the ``ref`` column).
    labels : tuple of str
        Plant state names (tauctl.models.linear_plant).
    loop : SampledLoop
        The one-period map that produced it.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    ref: np.ndarray
    labels: tuple[str, ...]
    loop: SampledLoop


def _smooth9(u: float) -> list[float]:
    """sim_reference.c smooth9: s(u) = u^5 (126 - 420u + 540u^2 - 315u^3 + 70u^4), derivatives."""
    if u <= 0.0:
        return [0.0] * 5
    if u >= 1.0:
        return [1.0, 0.0, 0.0, 0.0, 0.0]
    u2 = u * u
    u3 = u2 * u
    u4 = u3 * u
    return [
        u4 * u * (126.0 + u * (-420.0 + u * (540.0 + u * (-315.0 + 70.0 * u)))),
        u4 * (630.0 + u * (-2520.0 + u * (3780.0 + u * (-2520.0 + 630.0 * u)))),
        u3 * (2520.0 + u * (-12600.0 + u * (22680.0 + u * (-17640.0 + 5040.0 * u)))),
        u2 * (7560.0 + u * (-50400.0 + u * (113400.0 + u * (-105840.0 + 35280.0 * u)))),
        u * (15120.0 + u * (-151200.0 + u * (453600.0 + u * (-529200.0 + 211680.0 * u)))),
    ]


def reference(sc: Scenario, t: float) -> np.ndarray:
    """rho(t) = (r, r', r'', r''', r'''') of the scenario's [reference], operation for operation
    as sim_reference_eval (sim/sim_reference.c) computes it."""
    ref = sc.reference
    r = [0.0] * 5
    a = ref.amplitude
    tt = t - ref.t0
    if ref.kind == "step":
        r[0] = a if tt >= 0.0 else 0.0
    elif ref.kind == "square":
        if tt >= 0.0 and ref.period > 0.0:
            ph = math.fmod(tt, ref.period)
            r[0] = a if ph < 0.5 * ref.period else 0.0
    elif ref.kind == "rest_to_rest":
        tr = ref.duration
        if not tr > 0.0:
            r[0] = a if tt >= 0.0 else 0.0
        else:
            s = _smooth9(tt / tr)
            if ref.hold > 0.0:
                sr = _smooth9((tt - tr - ref.hold) / tr)
                s = [x - y for x, y in zip(s, sr, strict=True)]
            scale = a
            for i in range(5):
                r[i] = scale * s[i]
                scale /= tr
    elif ref.kind == "ramp":
        if tt >= 0.0:
            r[0] = ref.velocity * tt
            r[1] = ref.velocity
        if ref.hold > 0.0 and tt >= ref.hold:
            # an offset on top of the slide: a step, or a linear rise over ref.rise
            u = tt - ref.hold
            if ref.rise > 0.0 and u < ref.rise:
                r[0] += a * (u / ref.rise)
                r[1] += a / ref.rise
            else:
                r[0] += a
    return np.array(r)


def predict(sc: Scenario, cfg: FirmwareConfig, duration: float | None = None) -> Prediction:
    """The firmware's sampled linear loop propagated over the scenario: :func:`predict_loop` of
    :func:`firmware_loop` (``cfg`` is :func:`tauctl.quantize.quantize` of ``sc``)."""
    return predict_loop(sc, firmware_loop(sc, cfg), duration)


def predict_loop(sc: Scenario, loop: SampledLoop, duration: float | None = None) -> Prediction:
    """Propagate the sampled linear loop X_{k+1} = Phi X_k + Gamma rho_k + c over the scenario.

    The linear prediction of :func:`tauctl.simulate.simulate`: same ticks t_k = k / rate,
    N = round(duration rate) rows, the reference rho_k as sim_reference_eval gives it (step,
    square, ramp, rest_to_rest with its derivatives: the fblin feed-forward h*''''), and X_0 as the
    simulator and the firmware start:

    - the plant state from [initial] (q, q'; other states such as the LuGre bristle z are 0);
    - the sensed history before t = 0 equal to the initial coordinates (sim_runner.c pre-fills
      it: a constant past);
    - the commands in flight (computation delay, actuation delay) 0: the actuator holds 0 until
      the first command takes effect;
    - every controller delay line pre-filled with 0 (tau_delay_reset(…, 0) in tau_*_reset, which
      tau_loop runs when it enables the loop at the first tick), the PID integrator and
      derivative filter 0;
    - the velocity estimator primed as tau_vel's first step (previous sample = the first sample,
      filter 0: rate 0 at k = 0) and tau_pid_tdf's first step (d = 0).

    Parameters
    ----------
    sc : Scenario
    loop : SampledLoop
        :func:`sampled_loop` of ``sc`` (or :func:`firmware_loop`).
    duration : float, optional
        Override of [sim] duration [s].
    """
    rate = sc.loop.rate
    ts_ = 1.0 / rate
    dur = float(sc.sim.duration if duration is None else duration)
    nper = int(np.floor(dur * rate + 0.5))  # llround for positive values
    if nper < 1:
        raise ScenarioError("sim.duration", "a duration of at least one loop period", dur)
    np_ = loop.n_plant
    red = _reduction_for_prediction(loop)
    hist = red.max_delay + 1
    budget.check(
        "sim.duration",
        budget.array_bytes(nper, np_ + 8) + budget.array_bytes(nper + hist, red.n),
        got=f"{dur:g} s ({nper} periods at {rate:g} Hz)",
        what="a prediction",
    )
    rho = np.array([reference(sc, float(k) * ts_) for k in range(nper)])
    xs, uu = _propagate(loop, red, rho, nper)
    uu += rho @ loop.Du
    t = np.arange(nper) * ts_
    plant = linear_plant(sc)
    return Prediction(t, xs, uu, rho[:, 0].copy(), tuple(plant.state_labels), loop)


def _reduction_for_prediction(loop: SampledLoop):
    """The copy chains of P that also carry no reference or constant input (their values are
    their roots' past values exactly)."""
    return reduce_map(loop.P, computed=np.any(loop.Gamma != 0.0, axis=1) | (loop.c != 0.0))


def _propagate(loop: SampledLoop, red, rho: np.ndarray, nper: int):
    """X_{k+1} = P X_k + Gamma rho_k + c on the computed states only: a copy at depth d of root
    j holds y_{k-d}[j], read from the history of y (the initial X supplies the past)."""
    keep = red.keep
    n = keep.size
    dmax = red.max_delay
    pos = np.full(loop.size, -1)
    pos[keep] = np.arange(n)
    hist = np.zeros((nper + dmax + 1, n))
    known = np.zeros((dmax + 1, n), dtype=bool)
    x0 = loop.x0
    hist[dmax] = x0[keep]
    known[0] = True
    cop = np.flatnonzero(red.depth > 0)
    rr, dd = pos[red.root[cop]], red.depth[cop]
    exact = True
    for j, d, v in zip(rr, dd, x0[cop], strict=True):
        if known[d, j] and hist[dmax - d, j] != v:
            exact = False
            break
        hist[dmax - d, j] = v
        known[d, j] = True
    drive = loop.Gamma[keep]
    cvec = loop.c[keep]
    np_ = loop.n_plant
    xs = np.empty((nper, np_))
    uu = np.empty(nper)
    if not exact or np.any(pos[:np_] < 0):
        # an initial state the reduced history cannot hold: propagate P itself
        xk = x0.copy()
        full_drive = loop.Gamma
        for k in range(nper):
            xs[k] = xk[:np_]
            uu[k] = loop.Cu @ xk
            xk = loop.P @ xk + full_drive @ rho[k] + loop.c
        return xs, uu
    # u_k = Cu . X_k: the command reads copies (the delay lines' outputs) through their roots
    cu_terms: dict[int, np.ndarray] = {}
    for i in np.flatnonzero(loop.Cu):
        d = int(red.depth[i])
        cu_terms.setdefault(d, np.zeros(n))[pos[red.root[i]]] += loop.Cu[i]
    terms = [(d, c) for d, c in red.terms]
    plant_idx = pos[:np_]
    for k in range(nper):
        row = dmax + k
        yk = hist[row]
        xs[k] = yk[plant_idx]
        uu[k] = sum(float(c @ hist[row - d]) for d, c in cu_terms.items())
        nxt = drive @ rho[k] + cvec
        for d, c in terms:
            nxt = nxt + c @ hist[row - d]
        hist[row + 1] = nxt
    return xs, uu


def linear_settling(
    sc: Scenario,
    cfg: FirmwareConfig,
    duration: float | None = None,
    *,
    band: float = 0.02,
    coordinate: int = 0,
) -> dict:
    """Settling and rise time of the predicted response of coordinate q_coordinate.

    From the start of the reference's last manoeuvre (the last step or square-wave edge, the
    start of the last rest-to-rest move, the ramp's start; t = 0 for a free response), the
    response settles when it stays within ``band`` x its largest deviation from the final value
    (the value at the end of the prediction) from then on; the rise time is 10 % -> 90 % of
    the move from the value before the manoeuvre to the final value. Returns ``{"t_settle",
    "t_rise", "final", "excursion", "t_start"}`` (times after t_start [s]; None when not
    reached within the duration).
    """
    pr = predict(sc, cfg, duration)
    plant = linear_plant(sc)
    y = pr.x @ plant.Cq[coordinate]
    ref = pr.ref
    changes = np.flatnonzero(np.abs(np.diff(ref)) > 0)
    i0 = 0
    if changes.size:
        gaps = np.flatnonzero(np.diff(changes) > 1)  # runs of consecutive changes
        i0 = int(changes[gaps[-1] + 1 if gaps.size else 0]) + 1
    final = float(y[-1])
    seg = y[i0:]
    start = float(y[i0 - 1]) if i0 > 0 else float(y[0])
    exc = float(np.max(np.abs(seg - final)))
    out: dict[str, object] = {
        "t_start": float(pr.t[i0]),
        "final": final,
        "excursion": exc,
        "t_settle": None,
        "t_rise": None,
    }
    if exc == 0.0:
        out["t_settle"] = 0.0
        return out
    outside = np.flatnonzero(np.abs(seg - final) > band * exc)
    if outside.size == 0:
        out["t_settle"] = 0.0
    elif outside[-1] + 1 < seg.size:
        out["t_settle"] = float(pr.t[i0 + outside[-1] + 1] - pr.t[i0])
    move = final - start
    if move != 0.0:
        frac = (seg - start) / move
        a = np.flatnonzero(frac >= 0.1)
        b = np.flatnonzero(frac >= 0.9)
        if a.size and b.size:
            out["t_rise"] = float(pr.t[i0 + b[0]] - pr.t[i0 + a[0]])
    return out
