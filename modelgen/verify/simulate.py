"""Closed-loop simulation: stiff-capable solve_ivp, fixed-step RK4, P monitoring, metrics.

Both integrators take ``f(t, z) -> dz`` on a flat state and an optional *monitor* on the packed
Riccati state inside ``z``: the loss of positive definiteness (lambda_min(P) crossing 0) and a
finite escape (||P||_2 crossing :data:`ESCAPE_NORM`) stop the integration and are returned as
findings (``status``, ``t_event``, the values at the event), never raised.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from modelgen.analysis.metrics import integral as _trapz
from modelgen.analysis.metrics import settling_time

__all__ = [
    "ESCAPE_NORM",
    "PMonitor",
    "MonitorSet",
    "as_monitor_set",
    "Trajectory",
    "integrate_ivp",
    "integrate_rk4",
    "tracking_metrics",
    "state_settling",
    "settling_time",
    "NEVER_SETTLED",
]

#: ||P||_2 above which the Riccati state is declared to have escaped (finite escape time).
ESCAPE_NORM = 1e6

#: solve_ivp has stalled when :data:`STALL_WINDOW` right-hand side evaluations advance t by less
#: than ``STALL_FRACTION * horizon`` (a solution running into a singularity shrinks the step
#: size without end); the fixed-step fallback then takes over.
STALL_WINDOW = 2000
STALL_FRACTION = 1e-6


class _Budget(Exception):
    """solve_ivp stalled (see :data:`STALL_WINDOW`)."""


@dataclass(frozen=True)
class PMonitor:
    """Where the packed P sits in z (``start``) and its size n."""

    start: int
    n: int

    @property
    def size(self) -> int:
        return self.n * (self.n + 1) // 2

    def matrix(self, z: np.ndarray) -> np.ndarray:
        """The full symmetric P from the state vector(s) (last axis)."""
        packed = z[..., self.start:self.start + self.size]
        idx = np.empty((self.n, self.n), dtype=int)
        k = 0
        for i in range(self.n):
            for j in range(i, self.n):
                idx[i, j] = idx[j, i] = k
                k += 1
        return packed[..., idx]

    def eig(self, z: np.ndarray) -> np.ndarray:
        """Eigenvalues of P (ascending), for one state or a batch."""
        P = self.matrix(z)
        if not np.all(np.isfinite(P)):
            return np.full(P.shape[:-1], np.nan)
        return np.linalg.eigvalsh(P)

    def classify(self, z: np.ndarray) -> str | None:
        """'lost_positive_definiteness', 'finite_escape' or None for one state."""
        e = self.eig(z)
        if not np.all(np.isfinite(e)):
            return "finite_escape"
        if e[-1] > ESCAPE_NORM:
            return "finite_escape"
        if e[0] <= 0.0:
            return "lost_positive_definiteness"
        return None


@dataclass(frozen=True)
class MonitorSet:
    """The positive definite state blocks of a closed loop, each a :class:`PMonitor` by name,
    and optionally a *domain* margin ``domain(t, z)`` (the smallest margin of the controller's
    ``domain`` function, named ``domain_name``): the simulation stops when any block leaves the
    cone or escapes, or the margin crosses zero (the first one reported)."""

    blocks: tuple[tuple[str, PMonitor], ...]
    domain: Callable[[float, np.ndarray], float] | None = None
    domain_name: str = ""

    def min_eig(self, z: np.ndarray) -> float:
        """The smallest eigenvalue over the blocks (NaN when one is not finite; inf when there
        are none)."""
        return min((float(m.eig(z)[0]) for _, m in self.blocks), default=np.inf)

    def max_eig(self, z: np.ndarray) -> float:
        """The largest eigenvalue over the blocks (NaN when one is not finite)."""
        return max((float(m.eig(z)[-1]) for _, m in self.blocks), default=0.0)

    def margin(self, t: float, z: np.ndarray) -> float:
        """The domain margin at (t, z) (inf without a domain; -1 when not finite)."""
        if self.domain is None:
            return np.inf
        v = float(self.domain(t, z))
        return v if np.isfinite(v) else -1.0

    def classify(self, z: np.ndarray, t: float | None = None) -> str | None:
        """'lost_positive_definiteness', 'finite_escape', 'left_domain' or None for one
        state (the domain is checked when ``t`` is given)."""
        for _, m in self.blocks:
            bad = m.classify(z)
            if bad is not None:
                return bad
        if t is not None and self.margin(t, z) <= 0.0:
            return "left_domain"
        return None

    def detail(self, t: float, z: np.ndarray) -> dict[str, Any]:
        """The values at an event: per block B, ``eig_B`` and the matrix ``B``; the domain
        margin."""
        out: dict[str, Any] = {"t": float(t)}
        for name, m in self.blocks:
            e = m.eig(z)
            out[f"eig_{name}"] = [float(v) for v in e]
            out[name] = m.matrix(z).tolist() if np.all(np.isfinite(e)) else None
        if self.domain is not None:
            out["domain"] = self.domain_name
            out["domain_margin"] = self.margin(t, z)
        return out


def as_monitor_set(monitor: PMonitor | MonitorSet | None) -> MonitorSet | None:
    """A MonitorSet from one PMonitor (named P), a MonitorSet, or None (no blocks: None)."""
    if isinstance(monitor, PMonitor):
        return MonitorSet((("P", monitor),))
    if monitor is None or (not monitor.blocks and monitor.domain is None):
        return None
    return monitor


@dataclass
class Trajectory:
    """Samples of a simulation and how it ended."""

    t: np.ndarray
    z: np.ndarray
    status: str = "ok"
    t_event: float | None = None
    event: dict[str, Any] = field(default_factory=dict)
    method: str = ""
    nfev: int = 0
    message: str = ""

    def to_dict(self) -> dict[str, Any]:
        """Status summary (no samples)."""
        return {"status": self.status, "t_event": self.t_event, "event": self.event,
                "method": self.method, "nfev": self.nfev, "message": self.message,
                "t_end": float(self.t[-1]) if len(self.t) else None}


def integrate_ivp(
    f: Callable[[float, np.ndarray], np.ndarray],
    z0: np.ndarray,
    horizon: float,
    *,
    method: str = "LSODA",
    rtol: float = 1e-8,
    atol: float = 1e-10,
    samples: int = 2001,
    monitor: PMonitor | MonitorSet | None = None,
    fallback_dt: float | None = None,
) -> Trajectory:
    """solve_ivp (LSODA/Radau/BDF are stiff-capable) with terminal P events and dense samples;
    when the events' root bracketing fails, fixed RK4 steps of ``fallback_dt`` locate them."""
    from scipy.integrate import solve_ivp

    monitor = as_monitor_set(monitor)
    t_eval = np.linspace(0.0, horizon, samples)
    events = []
    z0 = np.asarray(z0, dtype=float)
    bad = monitor.classify(z0, 0.0) if monitor is not None else None
    if bad is not None:  # outside the domain (or cone) already: no crossing to detect
        return Trajectory(np.array([0.0]), z0[None, :], bad, 0.0, monitor.detail(0.0, z0),
                          method=method)
    if monitor is not None:
        def lost_pd(t, z):
            if not monitor.blocks:
                return 1.0
            e = monitor.min_eig(z)
            return e if np.isfinite(e) else -1.0

        def escape(t, z):
            e = monitor.max_eig(z)
            return float(ESCAPE_NORM - e) if np.isfinite(e) else -1.0

        def left_domain(t, z):
            return monitor.margin(t, z) if monitor.domain is not None else 1.0

        for ev in (lost_pd, escape, left_domain):
            ev.terminal = True
            ev.direction = -1
            events.append(ev)
    with np.errstate(over="ignore", invalid="ignore"):
        progress = {"calls": 0, "t": 0.0}

        def counted(t, z):
            progress["calls"] += 1
            if fallback_dt is not None and progress["calls"] % STALL_WINDOW == 0:
                if t - progress["t"] < STALL_FRACTION * horizon:
                    raise _Budget(f"the step size vanished near t = {t:.6g} ({STALL_WINDOW} "
                                  "right-hand side evaluations without progress)")
                progress["t"] = t
            return f(t, z)

        try:
            sol = solve_ivp(counted, (0.0, horizon), np.asarray(z0, dtype=float), method=method,
                            t_eval=t_eval, rtol=rtol, atol=atol, events=events or None)
        except (ValueError, _Budget) as err:
            if fallback_dt is None or not (isinstance(err, _Budget) or "different signs" in
                                           str(err)):
                raise
            # an event function that jumps (a matrix turning singular inside one step) defeats
            # the root bracketing, and a solution running into a singularity makes the step
            # size vanish: locate the event with fixed steps instead, and say so
            traj = integrate_rk4(f, z0, horizon, fallback_dt, monitor=monitor,
                                 sample_every=max(1, int(round(horizon / fallback_dt
                                                               / (samples - 1)))))
            traj.message = (f"{method} event location failed ({err}); the event was located "
                            f"by {traj.method} instead")
            return traj
    traj = Trajectory(sol.t, sol.y.T, method=method, nfev=int(sol.nfev), message=sol.message)
    if monitor is not None and sol.status == 1:
        for k, name in enumerate(("lost_positive_definiteness", "finite_escape", "left_domain")):
            if len(sol.t_events[k]):
                te, ze = float(sol.t_events[k][0]), sol.y_events[k][0]
                traj.status, traj.t_event = name, te
                traj.event = monitor.detail(te, ze)
                # keep the samples up to the event and append the event state
                traj.t = np.append(traj.t[traj.t < te], te)
                traj.z = np.vstack([sol.y.T[sol.t < te], ze[None, :]])
                break
    elif sol.status < 0:
        traj.status = "integration_failed"
        traj.t_event = float(sol.t[-1]) if len(sol.t) else 0.0
        if monitor is not None and len(sol.t):
            traj.event = monitor.detail(sol.t[-1], sol.y.T[-1])
    return traj


def integrate_rk4(
    f: Callable[[float, np.ndarray], np.ndarray],
    z0: np.ndarray,
    horizon: float,
    dt: float,
    *,
    monitor: PMonitor | MonitorSet | None = None,
    sample_every: int = 1,
) -> Trajectory:
    """Classical fixed-step RK4 (for code-level comparisons: identical steps on both sides)."""
    monitor = as_monitor_set(monitor)
    steps = int(round(horizon / dt))
    z = np.asarray(z0, dtype=float).copy()
    ts, zs = [0.0], [z.copy()]
    status, t_event, event = "ok", None, {}
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(steps):
            t = k * dt
            k1 = f(t, z)
            k2 = f(t + dt / 2, z + dt / 2 * k1)
            k3 = f(t + dt / 2, z + dt / 2 * k2)
            k4 = f(t + dt, z + dt * k3)
            z = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            tn = (k + 1) * dt
            bad = monitor.classify(z, tn) if monitor is not None else None
            if bad is None and not np.all(np.isfinite(z)):
                bad = "integration_failed"
            if bad is not None:
                status, t_event = bad, tn
                event = monitor.detail(tn, z) if monitor is not None else {}
                ts.append(tn)
                zs.append(z.copy())
                break
            if (k + 1) % sample_every == 0 or k + 1 == steps:
                ts.append(tn)
                zs.append(z.copy())
    return Trajectory(np.array(ts), np.array(zs), status, t_event, event, method=f"RK4 dt={dt:g}",
                      nfev=4 * len(ts))


#: The metrics of :func:`tracking_metrics` and :func:`state_settling` that are None when the
#: error never settled within the horizon (a claim reads them as infinite, not as missing).
NEVER_SETTLED = ("settling_time_s", "settling_time_claim_states_s")


def tracking_metrics(
    t: np.ndarray,
    err: np.ndarray,
    u: np.ndarray,
    gain_norm: np.ndarray,
    band_fraction: float,
    claim_index: list[int] | None = None,
) -> dict[str, Any]:
    """Settling time (2 % band of ||e(0)||), IAE = int ||e||_2 dt (and per entry, int |e_i|
    dt), final error norm, control energy int ||u||^2 dt, max ||K(t)||_2, the mean-square
    error (1/T) int ||e||^2 dt; settling also on the claim's states."""
    en = np.linalg.norm(err, axis=1)
    band = band_fraction * float(en[0]) if en[0] > 0 else band_fraction
    out: dict[str, Any] = {
        "settling_time_s": settling_time(t, en, band),
        "settling_band": band,
        "iae": _trapz(en, t),
        "mse": _trapz(en ** 2, t) / float(t[-1] - t[0]) if len(t) > 1 else float(en[0] ** 2),
        "final_error": float(en[-1]),
        "final_error_vector": [float(v) for v in err[-1]],
        "iae_vector": [_trapz(np.abs(err[:, i]), t) for i in range(err.shape[1])],
        "control_energy": _trapz((u ** 2).sum(axis=1), t),
        # oscillation of the error: its total variation sum_k |e_i(t_k+1) - e_i(t_k)|
        "total_variation_vector": [float(np.abs(np.diff(err[:, i])).sum())
                                   for i in range(err.shape[1])],
        "control_energy_vector": [_trapz(u[:, j] ** 2, t) for j in range(u.shape[1])],
        "max_gain_norm": float(np.max(gain_norm)) if len(gain_norm) else None,
        "t_end": float(t[-1]),
    }
    if claim_index:
        ec = np.linalg.norm(err[:, claim_index], axis=1)
        bc = band_fraction * float(ec[0]) if ec[0] > 0 else band_fraction
        out["settling_time_claim_states_s"] = settling_time(t, ec, bc)
        out["settling_band_claim_states"] = bc
        out["total_variation_claim_states"] = float(
            sum(np.abs(np.diff(err[:, i])).sum() for i in claim_index))
        # looser bands, reported beside the 2 % figure (never used to pass a check)
        out["settling_claim_states_by_band_s"] = {
            f"{int(round(100 * f))}%": settling_time(t, ec, f * float(ec[0]))
            for f in (0.02, 0.05, 0.10, 0.20)} if ec[0] > 0 else {}
    return out


def state_settling(
    t: np.ndarray, err: np.ndarray, ref: np.ndarray, band_fraction: float
) -> dict[str, Any]:
    """One tracked state's settling time: the first time from which |e| stays within
    ``band_fraction`` x max(|e(0)|, the reference's range) (a state whose reference starts on
    the state, like a dive from the surface, is judged against the manoeuvre, not a zero error)."""
    scale = max(abs(float(err[0])), float(np.ptp(ref)) if len(ref) else 0.0)
    band = band_fraction * scale if scale > 0 else band_fraction
    return {"settling_time_s": settling_time(t, np.abs(err), band), "settling_band": band}
