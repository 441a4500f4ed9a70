"""Linear retarded delay differential equations x'(t) = A0 x(t) + sum_k Ak x(t - tau_k).

:class:`DDE` is the one model type the spectrum engine, the design tools and the verification step
share. It is a frozen dataclass whose matrices are validated at construction (square, equal sizes,
finite, delays finite and >= 0) and stored as read-only float arrays.

Constructors:

- ``DDE(A0, delays=[(tau, A), ...])`` directly;
- :meth:`DDE.from_state_space` for x' = A x + B u with delayed state feedback
  u = sum_k Kk x(t - tau_k);
- :meth:`DDE.from_mechanical` for M q'' + C q' + K q = B u with delayed feedback
  u = sum_k (Gq_k q(t - tau_k) + Gv_k q'(t - tau_k)), the form of the four papers' closed loops.

The characteristic matrix is Delta(s) = s I - A0 - sum_k Ak exp(-s tau_k); its zeros (the
characteristic roots) are computed by :mod:`tauctl.spectrum`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .errors import ModelError

__all__ = ["DDE", "Feedback"]


def _as_matrix(value: object, name: str, n: int | None = None) -> np.ndarray:
    """Validate a real square matrix (lists, arrays, or a scalar for a 1x1 system)."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{name}: expected a real square matrix, got {value!r}") from exc
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1] or arr.shape[0] == 0:
        raise ModelError(f"{name}: expected a non-empty square matrix, got shape {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise ModelError(
            f"{name}: expected a {n}x{n} matrix (the size of A0), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise ModelError(f"{name}: expected finite entries, got {arr.tolist()!r}")
    arr.setflags(write=False)
    return arr


def _as_delay(value: object, name: str) -> float:
    try:
        tau = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{name}: expected a finite number >= 0, got {value!r}") from exc
    if not np.isfinite(tau) or tau < 0.0:
        raise ModelError(f"{name}: expected a finite number >= 0, got {value!r}")
    return tau


@dataclass(frozen=True, eq=False)
class Feedback:
    """One delayed feedback term u += Kq q(t - tau) + Kv q'(t - tau) of a mechanical model.

    Parameters
    ----------
    tau : float
        Delay [s], >= 0.
    Kq : array_like, shape (m, n) or (n,)
        Gain on the delayed coordinates [input unit / coordinate unit]; a vector means one input.
    Kv : array_like, shape (m, n) or (n,)
        Gain on the delayed rates [input unit / (coordinate unit / s)].
    """

    tau: float
    Kq: object = None
    Kv: object = None


@dataclass(frozen=True, eq=False)
class DDE:
    """x'(t) = A0 x(t) + sum_k Ak x(t - tau_k), a linear retarded DDE with discrete delays.

    Parameters
    ----------
    A0 : array_like, shape (n, n)
        Undelayed state matrix [1/s].
    delays : sequence of (tau, A)
        Delay tau_k [s] (finite, >= 0) and its coefficient matrix A_k [1/s], shape (n, n).
        Terms with equal delays may be given separately; they are kept as given.
    labels : sequence of str, optional
        State names, for reports (``x0``, ``x1``, ... when omitted).

    Raises
    ------
    ModelError
        Naming the offending field (``A0``, ``delays[1].tau``, ``delays[0].A``, ...).
    """

    A0: np.ndarray
    delays: tuple[tuple[float, np.ndarray], ...] = ()
    labels: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        a0 = _as_matrix(self.A0, "A0")
        n = a0.shape[0]
        if self.delays is None or isinstance(self.delays, (str, bytes)):
            raise ModelError(f"delays: expected a sequence of (tau, A) pairs, got {self.delays!r}")
        terms = []
        try:
            items = list(self.delays)
        except TypeError as exc:
            raise ModelError(
                f"delays: expected a sequence of (tau, A) pairs, got {self.delays!r}"
            ) from exc
        for k, item in enumerate(items):
            try:
                tau_raw, a_raw = item
            except (TypeError, ValueError) as exc:
                raise ModelError(f"delays[{k}]: expected a (tau, A) pair, got {item!r}") from exc
            tau = _as_delay(tau_raw, f"delays[{k}].tau")
            terms.append((tau, _as_matrix(a_raw, f"delays[{k}].A", n)))
        labels = tuple(str(x) for x in self.labels) if self.labels else ()
        if labels and len(labels) != n:
            raise ModelError(f"labels: expected {n} names (one per state), got {len(labels)}")
        object.__setattr__(self, "A0", a0)
        object.__setattr__(self, "delays", tuple(terms))
        object.__setattr__(self, "labels", labels or tuple(f"x{i}" for i in range(n)))

    # ------------------------------------------------------------------ properties
    @property
    def n(self) -> int:
        """Number of states."""
        return int(self.A0.shape[0])

    @property
    def taus(self) -> np.ndarray:
        """The delays tau_k [s], in the order given."""
        return np.array([t for t, _ in self.delays], dtype=float)

    @property
    def tau_max(self) -> float:
        """Largest delay [s] (0 for an ODE)."""
        return float(max((t for t, _ in self.delays), default=0.0))

    @property
    def matrices(self) -> tuple[np.ndarray, ...]:
        """The delayed coefficient matrices A_k, in the order of :attr:`taus`."""
        return tuple(a for _, a in self.delays)

    # ------------------------------------------------------------------ characteristic matrix
    def char_matrix(self, s: complex) -> np.ndarray:
        """Delta(s) = s I - A0 - sum_k Ak exp(-s tau_k)."""
        d = s * np.eye(self.n, dtype=complex) - self.A0
        for tau, a in self.delays:
            d = d - a * np.exp(-s * tau)
        return d

    def char_matrix_derivative(self, s: complex) -> np.ndarray:
        """d Delta / ds = I + sum_k tau_k Ak exp(-s tau_k)."""
        d = np.eye(self.n, dtype=complex)
        for tau, a in self.delays:
            if tau != 0.0:
                d = d + (tau * np.exp(-s * tau)) * a
        return d

    def char_det(self, s: complex) -> complex:
        """det Delta(s), the characteristic quasi-polynomial (may overflow for large |s|)."""
        return complex(np.linalg.det(self.char_matrix(s)))

    def undelayed(self) -> np.ndarray:
        """A0 + sum_k Ak: the state matrix with every delay set to zero."""
        total = np.array(self.A0, dtype=float)
        for _, a in self.delays:
            total = total + a
        return total

    def similar(self, t: np.ndarray) -> DDE:
        """The similar system T^-1 A_k T (same spectrum), for balancing or coordinate changes."""
        t = np.asarray(t, dtype=float)
        ti = np.linalg.inv(t)
        return DDE(
            ti @ self.A0 @ t, tuple((tau, ti @ a @ t) for tau, a in self.delays), self.labels
        )

    def merged(self) -> DDE:
        """The same system with equal delays summed and zero delays folded into A0."""
        a0 = np.array(self.A0, dtype=float)
        by_tau: dict[float, np.ndarray] = {}
        for tau, a in self.delays:
            if tau == 0.0:
                a0 = a0 + a
            elif tau in by_tau:
                by_tau[tau] = by_tau[tau] + a
            else:
                by_tau[tau] = np.array(a, dtype=float)
        terms = tuple((tau, by_tau[tau]) for tau in sorted(by_tau) if np.any(by_tau[tau] != 0.0))
        return DDE(a0, terms, self.labels)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_state_space(
        cls,
        A: object,
        B: object,
        feedback: Iterable[tuple[float, object]] = (),
        labels: Sequence[str] = (),
    ) -> DDE:
        """x' = A x + B u with u = sum_k Kk x(t - tau_k).

        Parameters
        ----------
        A : array_like, shape (n, n)
            Plant state matrix [1/s].
        B : array_like, shape (n, m) or (n,)
            Input matrix; a vector means one input.
        feedback : iterable of (tau, K)
            Delay [s] and gain K, shape (m, n) (or (n,) for one input). Sign convention:
            u = +K x(t - tau); a stabilising negative feedback has negative entries.
        """
        a = _as_matrix(A, "A")
        n = a.shape[0]
        b = _input_matrix(B, "B", n)
        m = b.shape[1]
        terms = []
        for k, item in enumerate(feedback):
            try:
                tau_raw, k_raw = item
            except (TypeError, ValueError) as exc:
                raise ModelError(f"feedback[{k}]: expected a (tau, K) pair, got {item!r}") from exc
            tau = _as_delay(tau_raw, f"feedback[{k}].tau")
            gain = _gain_matrix(k_raw, f"feedback[{k}].K", m, n)
            terms.append((tau, b @ gain))
        return cls(a, tuple(terms), tuple(labels)).merged()

    @classmethod
    def from_mechanical(
        cls,
        M: object,
        C: object,
        K: object,
        B: object,
        feedback: Iterable[Feedback | tuple] = (),
    ) -> DDE:
        """M q'' + C q' + K q = B u, u = sum_k (Gq_k q(t - tau_k) + Gv_k q'(t - tau_k)).

        The state is x = (q, q'), so A0 = [[0, I], [-M^-1 K, -M^-1 C]] and each feedback term adds
        A_k = [[0, 0], [M^-1 B Gq_k, M^-1 B Gv_k]] at delay tau_k.

        Parameters
        ----------
        M, C, K : array_like, shape (n, n)
            Mass [kg or kg·m²], damping [N·s/m] and stiffness [N/m] matrices (SI, any consistent
            set). M must be nonsingular.
        B : array_like, shape (n, m) or (n,)
            Input distribution matrix.
        feedback : iterable of :class:`Feedback` or (tau, Gq, Gv) tuples
            Gq, Gv shape (m, n) (or (n,) for one input); ``None`` means zero. Sign convention:
            u = +Gq q(t - tau) + Gv q'(t - tau).

        Raises
        ------
        ModelError
            Singular or ill-conditioned M, mismatched sizes, non-finite entries, bad delays.
        """
        m_mat = _as_matrix(M, "M")
        n = m_mat.shape[0]
        c_mat = _as_matrix(C, "C", n)
        k_mat = _as_matrix(K, "K", n)
        b = _input_matrix(B, "B", n)
        ninp = b.shape[1]
        cond = np.linalg.cond(m_mat)
        if not np.isfinite(cond) or cond > 1e12:
            raise ModelError(
                f"M: expected a nonsingular mass matrix, got a singular one (condition number "
                f"{cond:.3g}); M q'' = ... cannot be solved for q''"
            )
        minv_k = np.linalg.solve(m_mat, k_mat)
        minv_c = np.linalg.solve(m_mat, c_mat)
        minv_b = np.linalg.solve(m_mat, b)
        z = np.zeros((n, n))
        a0 = np.block([[z, np.eye(n)], [-minv_k, -minv_c]])
        terms = []
        for k, item in enumerate(feedback):
            if isinstance(item, Feedback):
                tau_raw, gq_raw, gv_raw = item.tau, item.Kq, item.Kv
            else:
                try:
                    tau_raw, gq_raw, gv_raw = item
                except (TypeError, ValueError) as exc:
                    raise ModelError(
                        f"feedback[{k}]: expected (tau, Gq, Gv), got {item!r}"
                    ) from exc
            tau = _as_delay(tau_raw, f"feedback[{k}].tau")
            gq = _gain_matrix(gq_raw, f"feedback[{k}].Kq", ninp, n)
            gv = _gain_matrix(gv_raw, f"feedback[{k}].Kv", ninp, n)
            ak = np.block([[z, z], [minv_b @ gq, minv_b @ gv]])
            terms.append((tau, ak))
        labels = tuple(f"q{i}" for i in range(n)) + tuple(f"q{i}'" for i in range(n))
        return cls(a0, tuple(terms), labels).merged()


def _input_matrix(value: object, name: str, n: int) -> np.ndarray:
    try:
        b = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ModelError(
            f"{name}: expected a real {n}-vector or {n}xm matrix, got {value!r}"
        ) from exc
    if b.ndim == 0 and n == 1:
        b = b.reshape(1, 1)
    if b.ndim == 1:
        b = b.reshape(-1, 1)
    if b.ndim != 2 or b.shape[0] != n or b.shape[1] == 0:
        raise ModelError(f"{name}: expected {n} rows (one per coordinate), got shape {b.shape}")
    if not np.all(np.isfinite(b)):
        raise ModelError(f"{name}: expected finite entries, got {b.tolist()!r}")
    return b


def _gain_matrix(value: object, name: str, m: int, n: int) -> np.ndarray:
    if value is None:
        return np.zeros((m, n))
    try:
        g = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{name}: expected a real {m}x{n} gain matrix, got {value!r}") from exc
    if g.ndim == 0 and n == 1:
        g = g.reshape(1, 1)
    if g.ndim == 1 and m == 1:
        g = g.reshape(1, -1)
    if g.shape != (m, n):
        raise ModelError(f"{name}: expected shape ({m}, {n}) (inputs x coordinates), got {g.shape}")
    if not np.all(np.isfinite(g)):
        raise ModelError(f"{name}: expected finite entries, got {g.tolist()!r}")
    return g
