"""Scenario -> linear models: the plant (A, B, Cq, Cv) and the closed-loop DDE.

:func:`linear_plant` linearises the scenario's plant about its operating point and returns the
state-space triple in the simulator's state order (so that simulated states and model states
match one to one):

=================  ==========================================  =======================
model              state x                                     input u
=================  ==========================================  =======================
two_mass           x1, x1', x2, x2'  [m, m/s]                  F [N]
flexible_joint     theta1, theta1', theta2, theta2' [rad, /s]  V [V]
motion_stage       X, X' [m, m/s], bristle deflection z [m]    u [N]
two_link_arm       theta1, theta2, theta1', theta2' [rad, /s]  T_m [N·m]
linear             q_1..q_n, q_1'..q_n'                        u
=================  ==========================================  =======================

- two_mass: szaksz-stepan-2021 Eqs. (1)-(2); the Coulomb friction is left out of the linear
  model, as in the paper's stability analysis ("a conservative estimate", Sec. 2).
- flexible_joint: ochoa-ortega-2019 Eqs. (30)-(32) linearised at theta = 0 (sin phi ~ phi).
- motion_stage: gupta-wang-barry-2020 Eqs. (1), (6)-(9) linearised about steady sliding at the
  ramp reference velocity V (the paper's v_rv, Eqs. 16-19, in SI units). With V = 0 (any other
  reference) the linearisation is the presliding one: z' = X', F = sigma0 z + (sigma1 + sigma2) X'.
- two_link_arm: araujo-2021 Eq. (14), the linearisation of Eq. (13) at theta1 = theta2 = 0,
  taken literally from Table 1 (M12 = m2 l1 l2 / 2 with m2, not m2,eq).
- linear: the user's M, C, K, B.

:func:`closed_loop` closes the loop with the scenario's controller in continuous time, in the
linear regime (saturations inactive: tanh and clamp have slope 1 at 0), and returns a
:class:`~tauctl.dde.DDE` on the state (x, controller states). Every delay is the controller's
delay plus the sensing and actuation transport delays; the sampling effects (zero-order hold,
computation delay) belong to :mod:`tauctl.sampled`. Controller laws:

- pd: u = -Kp q_c(t - tau) - Kd q_c'(t - tau) (szaksz-stepan-2021 Eq. 3 linearised);
- pr: Eq. (42) of ochoa-ortega-2019 on the plant state, u = -kp x1 + kr x1(t - tau) - a1 x3 - a2 x4;
- fblin_pr / fblin_fs: the feedback-linearising law Eq. (40) with PR Eq. (42) or full state
  Eq. (65) on z = (h, h', h'', h''') (Eqs. 35-39), linearised: with no transport delay its
  spectrum is exactly that of Eq. (44) / Eq. (66);
- pid_tdf: gupta-wang-barry-2020 Eqs. (2)-(3), u = -kp a - kd a' - ki int(a) + K0 (a(t - T) - a),
  a = q_c - r; with d_filter_hz > 0 the derivative goes through a first-order low-pass;
- receptance: araujo-2021 Eq. (2), u = f' q'(t - tau_f) + g' q(t - tau_g);
- none: open loop.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .dde import DDE
from .errors import ModelError, ScenarioError
from .scenario import Scenario

__all__ = [
    "LinearPlant",
    "linear_plant",
    "closed_loop",
    "fblin_coordinates",
    "flexible_joint_kappa",
    "loop_delays",
]


@dataclass(frozen=True, eq=False)
class LinearPlant:
    """x' = A x + B u, coordinates q = Cq x and rates q' = Cv x (one input).

    Attributes
    ----------
    model : str
        Plant model name.
    A : ndarray (n, n)
        State matrix [1/s] (SI units throughout).
    B : ndarray (n, 1)
        Input matrix [state unit / (input unit · s)].
    Cq, Cv : ndarray (nq, n)
        Selectors of the generalized coordinates and of their rates.
    state_labels : tuple of str
    input_label : str
    operating_point : dict
        Linearisation point (e.g. the motion stage sliding velocity V [m/s]).
    """

    model: str
    A: np.ndarray
    B: np.ndarray
    Cq: np.ndarray
    Cv: np.ndarray
    state_labels: tuple[str, ...]
    input_label: str
    operating_point: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.A.shape[0])

    @property
    def nq(self) -> int:
        return int(self.Cq.shape[0])

    def open_loop_poles(self) -> np.ndarray:
        """Eigenvalues of A, sorted by descending real part."""
        ev = np.linalg.eigvals(self.A)
        return ev[np.lexsort((-ev.imag, -ev.real))]


def flexible_joint_kappa(p: dict) -> tuple[float, float, float, float, float]:
    """ochoa-ortega-2019 Eq. (32): kappa1..kappa4 [1/s, 1/s², 1/s², 1/s²], delta [rad/(V s²)]."""
    j1, j2 = p["J1"], p["J2"]
    k1 = p["km"] ** 2 * p["N"] ** 2 / (j1 * p["Rm"])
    k2 = p["ks"] / j1
    k3 = p["ks"] * (j1 + j2) / (j1 * j2)
    k4 = p["m"] * p["g"] * p["l"] / (2.0 * j2)
    delta = p["km"] * p["N"] / (j1 * p["Rm"])
    return k1, k2, k3, k4, delta


def _mech(m: np.ndarray, c: np.ndarray, k: np.ndarray, b: np.ndarray, field_prefix: str):
    n = m.shape[0]
    cond = np.linalg.cond(m)
    if not np.isfinite(cond) or cond > 1e12:
        raise ModelError(
            f"{field_prefix}M: expected a nonsingular mass matrix (condition {cond:.3g})"
        )
    a = np.zeros((2 * n, 2 * n))
    a[:n, n:] = np.eye(n)
    a[n:, :n] = -np.linalg.solve(m, k)
    a[n:, n:] = -np.linalg.solve(m, c)
    bb = np.zeros((2 * n, 1))
    bb[n:, 0] = np.linalg.solve(m, b)
    return a, bb


def _two_link_matrices(p: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """araujo-2021 Eq. (14) from Table 1 (literal: M12 = m2 l1 l2 / 2)."""
    m2eq = p["m2"] + p["m_enc"] + p["m_b"]
    b = 0.5 * p["m2"] * p["l1"] * p["l2"]
    m = np.array([[p["Jm"] + p["Jd"] + p["J1"] + m2eq * p["l1"] ** 2, b], [b, p["J2"]]])
    c = np.array([[p["c11"], p["c12"]], [p["c21"], p["c22"]]])
    ks = p["ks"]
    k = np.array(
        [
            [ks + (0.5 * p["m1"] + m2eq) * p["g"] * p["l1"], -ks],
            [-ks, ks + 0.5 * p["m2"] * p["g"] * p["l2"]],
        ]
    )
    return m, c, k


def linear_plant(sc: Scenario) -> LinearPlant:
    """The scenario's plant, linearised (see the module docstring for each model)."""
    if sc.plant is None:
        raise ScenarioError("plant", "a closed-loop scenario (this one is a bare DDE)")
    p = dict(sc.plant.params)
    model = sc.plant.model
    if model == "two_mass":
        m1, m2, k = p["m1"], p["m2"], p["k"]
        a = np.array(
            [[0, 1, 0, 0], [-k / m1, 0, k / m1, 0], [0, 0, 0, 1], [k / m2, 0, -k / m2, 0]], float
        )
        b = np.array([[0.0], [1.0 / m1], [0.0], [0.0]])
        cq = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
        cv = np.array([[0, 1.0, 0, 0], [0, 0, 0, 1.0]])
        return LinearPlant(model, a, b, cq, cv, ("x1", "x1'", "x2", "x2'"), "F")
    if model == "flexible_joint":
        k1, k2, k3, k4, d = flexible_joint_kappa(p)
        a = np.array(
            [[0, 1, 0, 0], [0, -k1, k2, 0], [0, 0, 0, 1], [-k4, k1, -k3 - k4, 0]], dtype=float
        )
        b = np.array([[0.0], [d], [0.0], [-d]])
        cq = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
        cv = np.array([[0, 1.0, 0, 0], [0, 0, 0, 1.0]])
        return LinearPlant(model, a, b, cq, cv, ("theta1", "theta1'", "theta2", "theta2'"), "V")
    if model == "motion_stage":
        mt, s0, s1, s2 = p["mt"], p["sigma0"], p["sigma1"], p["sigma2"]
        v = abs(sc.reference.velocity) if sc.reference.kind == "ramp" else 0.0
        if v > 0.0:
            ex = np.exp(-p["a_t"] * v)
            g = p["fc"] + (p["fs"] - p["fc"]) * ex
            gp = -p["a_t"] * (p["fs"] - p["fc"]) * ex
            pz = v * gp / g  # dz'/dX' (Eq. 7 linearised at steady sliding)
            qz = s0 * v / g  # -dz'/dz
            zs = g / s0
        else:
            pz, qz, zs, g = 1.0, 0.0, 0.0, p["fs"]
        a = np.array(
            [
                [0.0, 1.0, 0.0],
                [0.0, -(s2 + s1 * pz) / mt, -(s0 - s1 * qz) / mt],
                [0.0, pz, -qz],
            ]
        )
        b = np.array([[0.0], [1.0 / mt], [0.0]])
        op = {"V": v, "z_s": zs, "g": g}
        return LinearPlant(
            model, a, b, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]), ("X", "X'", "z"), "u", op
        )
    if model == "two_link_arm":
        m, c, k = _two_link_matrices(p)
        a, bb = _mech(m, c, k, np.array([1.0, 0.0]), "plant.")
        cq = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0]])
        cv = np.array([[0, 0, 1.0, 0], [0, 0, 0, 1.0]])
        return LinearPlant(model, a, bb, cq, cv, ("theta1", "theta2", "theta1'", "theta2'"), "T_m")
    if model == "linear":
        m = np.array(p["M"], float)
        a, bb = _mech(
            m, np.array(p["C"], float), np.array(p["K"], float), np.array(p["B"], float), "plant."
        )
        n = m.shape[0]
        cq = np.hstack([np.eye(n), np.zeros((n, n))])
        cv = np.hstack([np.zeros((n, n)), np.eye(n)])
        labels = tuple(f"q{i}" for i in range(n)) + tuple(f"q{i}'" for i in range(n))
        return LinearPlant(model, a, bb, cq, cv, labels, "u")
    raise ScenarioError("plant.model", "a known plant model", model)  # pragma: no cover


def fblin_coordinates(plant: LinearPlant) -> tuple[np.ndarray, np.ndarray, float]:
    """Linear part of the flexible-joint linearising coordinates (ochoa-ortega-2019 Eqs. 35-39).

    Returns T (4 x 4, rows = the Jacobians of z1..z4 at 0), L = the Jacobian of L_f^4 h at 0 and
    b = L_g L_f^3 h, so that z' = chain(z) + e4 (L x + b V) for the linearised plant. Built as
    T_1 = dh/dx = (1, 0, 1, 0), T_{k+1} = T_k A (relative degree 4: T_k B = 0 for k < 4), which
    reproduces the linear terms of Eq. (38).
    """
    if plant.model != "flexible_joint":
        raise ModelError("plant.model: feedback linearisation needs the flexible_joint plant")
    t = np.zeros((4, 4))
    t[0] = [1.0, 0.0, 1.0, 0.0]
    for k in range(1, 4):
        t[k] = t[k - 1] @ plant.A
    lvec = t[3] @ plant.A
    b = float(t[3] @ plant.B[:, 0])
    return t, lvec, b


def loop_delays(sc: Scenario, sampling_delay: bool = False) -> tuple[float, float]:
    """(tau_s, tau_a): sensing and actuation transport delays [s].

    With ``sampling_delay`` the actuation delay also carries the classical sampled-data
    equivalent delay: the computation delay (one period if loop.computation_delay) plus half a
    period for the zero-order hold.
    """
    ts = sc.sensor.delay
    ta = sc.actuator.delay
    if sampling_delay:
        per = sc.loop.period
        ta += per * (1.0 if sc.loop.computation_delay else 0.0) + 0.5 * per
    return ts, ta


class _Builder:
    """Collect x' = A0 x + sum_k A_k x(t - tau_k) on the augmented state (plant, controller)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.a0 = np.zeros((n, n))
        self.terms: list[tuple[float, np.ndarray]] = []

    def add(self, tau: float, m: np.ndarray) -> None:
        if tau == 0.0:
            self.a0 = self.a0 + m
        else:
            self.terms.append((tau, m))

    def dde(self, labels: tuple[str, ...]) -> DDE:
        return DDE(self.a0, tuple(self.terms), labels).merged()


def closed_loop(sc: Scenario, *, sampling_delay: bool = False) -> DDE:
    """The scenario's closed loop as a linear DDE (a bare DDE scenario is returned as is).

    Parameters
    ----------
    sc : Scenario
    sampling_delay : bool
        Add the sampled-data equivalent delay (computation delay + Ts/2) to the actuation delay,
        for a continuous approximation of the sampled loop. Off by default: the continuous model
        is the papers' model.
    """
    if sc.kind == "dde":
        return sc.system.to_dde()
    plant = linear_plant(sc)
    ctrl = sc.controller
    kind = ctrl.kind
    p = ctrl.params
    ts, ta = loop_delays(sc, sampling_delay)
    n = plant.n
    b = plant.B
    extra: tuple[str, ...] = ()
    if kind == "pid_tdf":
        extra = ("int(alpha)",) + (("alpha'_f",) if p["d_filter_hz"] > 0 else ())
    bl = _Builder(n + len(extra))
    big = slice(0, n)

    def on_x(tau: float, row: np.ndarray) -> None:
        """u contribution gain `row` on x(t - tau), applied through B after tau_s + tau_a."""
        m = np.zeros((bl.n, bl.n))
        m[big, big] = b @ row.reshape(1, -1)
        bl.add(tau + ts + ta, m)

    bl.add(0.0, _embed(plant.A, bl.n))
    if kind == "pd":
        c = p["channel"]
        on_x(p["tau"], -p["kp"] * plant.Cq[c] - p["kd"] * plant.Cv[c])
    elif kind == "pr":
        e = np.eye(n)
        on_x(0.0, -p["kp"] * e[0] - p["alpha1"] * e[2] - p["alpha2"] * e[3])
        on_x(p["tau"], p["kr"] * e[0])
    elif kind in ("fblin_pr", "fblin_fs"):
        t, lvec, bf = fblin_coordinates(plant)
        if kind == "fblin_pr":
            law = -p["kp"] * t[0] - p["alpha1"] * t[2] - p["alpha2"] * t[3]
            on_x(0.0, (law - lvec) / bf)
            on_x(p["tau"], p["kr"] * t[0] / bf)
        else:
            beta = np.array(p["beta"])
            on_x(0.0, (-(beta @ t) - lvec) / bf)
    elif kind == "pid_tdf":
        c = p["channel"]
        cq, cv = plant.Cq[c], plant.Cv[c]
        ii = n  # integral state: xi' = q_c(t - tau_s)
        m = np.zeros((bl.n, bl.n))
        m[ii, big] = cq
        bl.add(ts, m)
        on_x(0.0, -(p["kp"] + p["K0"]) * cq)
        on_x(p["T"], p["K0"] * cq)
        m = np.zeros((bl.n, bl.n))
        m[big, ii] = -p["ki"] * b[:, 0]
        bl.add(ta, m)
        if p["d_filter_hz"] > 0:
            wc = 2.0 * np.pi * p["d_filter_hz"]
            jf = n + 1  # filtered derivative: d' = wc (q_c'(t - tau_s) - d)
            m = np.zeros((bl.n, bl.n))
            m[jf, big] = wc * cv
            bl.add(ts, m)
            m = np.zeros((bl.n, bl.n))
            m[jf, jf] = -wc
            bl.add(0.0, m)
            m = np.zeros((bl.n, bl.n))
            m[big, jf] = -p["kd"] * b[:, 0]
            bl.add(ta, m)
        else:
            on_x(0.0, -p["kd"] * cv)
    elif kind == "receptance":
        on_x(p["tau_f"], np.array(p["f"]) @ plant.Cv)
        on_x(p["tau_g"], np.array(p["g"]) @ plant.Cq)
    elif kind == "none":
        pass
    else:  # pragma: no cover - the loader rejects unknown kinds
        raise ScenarioError("controller.kind", "a known controller", kind)
    return bl.dde(plant.state_labels + extra)


def _embed(a: np.ndarray, size: int) -> np.ndarray:
    m = np.zeros((size, size))
    m[: a.shape[0], : a.shape[1]] = a
    return m
