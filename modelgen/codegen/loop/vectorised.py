"""The driver's sampled-data method on a loop's numpy module, vectorised over a batch of runs.

:class:`NumpySampledLoop` runs ``<module>_SIM_SAMPLED`` of ``templates/c/loop_driver.c.jinja`` for
machines without a C compiler, on the loop module's generated numpy functions (vectorised over
leading axes), every run of a batch in one array. Step for step it is the C's arithmetic:

1. at the sample t_k, u from ``loop_outputs`` at (t_k, z_k), held over the sample;
2. the controller's blocks over dt by the tableau, its signals (plant, reference, t) held;
   where the module has the staged step (:data:`~modelgen.codegen.loop.module.LOOP_STAGED`),
   as the C: its invariants once a sample, u with the first stage, the later stages;
3. the plant and the reference model by ``substeps`` classic RK4 steps with u held;
4. the events at (t_k + dt, z_k+1), in the driver's order: per monitored block its escape
   (not finite, or lambda_max >= :data:`~modelgen.codegen.loop.module.ESCAPE_NORM`), then its
   loss of positive definiteness; the domain margins; a non-finite state entry. A run that
   stops drops out of the batch (the others' numbers never depend on it).

Positive definiteness is decided by eigenvalues here and by Cholesky factorisations in the C:
the same decisions except exactly at the boundary. A parameter set whose prepared entries are
not finite stops its run at t0 (``SINGULAR_PARAMETERS``), as the C's ``<module>_prepare``.
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from modelgen.codegen.integrators import INTEGRATORS
from modelgen.codegen.loop.module import ESCAPE_NORM, LOOP_STAGED
from modelgen.codegen.loop.runtime import BatchRun, empty_batch, event_what, grid_steps
from modelgen.codegen.loop.wiring import DOMAIN_ROLE, LoopBlock, LoopFunctions
from modelgen.errors import ModelgenError

__all__ = ["NumpySampledLoop", "load_numpy_loop"]

# the driver's status codes (templates/c/loop_driver.h.jinja)
_LOST, _ESCAPE, _DOMAIN, _NON_FINITE, _SINGULAR = 1, 2, 3, 4, 7
# the plant's RK4 (the driver's c4, b4)
_C4 = (0.0, 0.5, 0.5, 1.0)
_B4 = (1.0 / 6.0, 1.0 / 3.0, 1.0 / 3.0, 1.0 / 6.0)


def load_numpy_loop(files: dict[str, str], module: str, loop: LoopFunctions) -> NumpySampledLoop:
    """Import the numpy module of a rendered loop module (``render_loop(...).files``)."""
    from modelgen.codegen.backends.numpy import load_numpy_module

    text = next((t for rel, t in files.items() if Path(rel).name == f"{module}.py"), None)
    if text is None:
        raise ModelgenError(f"loop module {module}: no numpy module among its files")
    with tempfile.TemporaryDirectory(prefix="modelgen-loop-") as tmp:
        path = Path(tmp) / f"{module}.py"
        path.write_text(text)
        return NumpySampledLoop(load_numpy_module(path), loop)


def _unpack(packed: np.ndarray, n: int) -> np.ndarray:
    """Packed upper triangles (rows, n (n + 1) / 2), row by row, as full symmetric matrices."""
    i, j = np.triu_indices(n)
    full = np.empty(packed.shape[:-1] + (n, n))
    full[..., i, j] = packed
    full[..., j, i] = packed
    return full


class NumpySampledLoop:
    """A loop module's numpy functions and the sampled-data loop on them (see the module)."""

    def __init__(self, module, loop: LoopFunctions) -> None:
        self.module, self.loop = module, loop
        L = loop.layout
        self.n_plant = L.n_states + L.n_reference
        self.names = tuple(o.name for o in loop.outputs.outputs)
        self.sizes = {o.name: o.size for o in loop.outputs.outputs}
        self._monitored: tuple[LoopBlock, ...] = tuple(b for b in L.blocks if b.positive_definite)
        self._domain = L.extra(DOMAIN_ROLE)
        self._has_p = L.n_p > 0
        self._staged = hasattr(module, LOOP_STAGED.invariants)

    def _args(self, t: float, z: np.ndarray, p: np.ndarray | None, *mid) -> tuple:
        return (np.array([t]), z, *mid, *((p,) if self._has_p else ()))

    def outputs(self, t: float, z: np.ndarray, p: np.ndarray | None) -> dict[str, np.ndarray]:
        """``loop_outputs`` at (t, z) by name, each (rows, size)."""
        vals = self.module.loop_outputs(*self._args(t, z, p))
        vals = vals if isinstance(vals, tuple) else (vals,)
        return {
            n: np.broadcast_to(v, (len(z), self.sizes[n]))
            for n, v in zip(self.names, vals, strict=True)
        }

    def classify(
        self, t: float, z: np.ndarray, p: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """The driver's event at (t, z) per row: (status codes, index), 0 where none."""
        status, index = np.zeros(len(z), dtype=int), np.zeros(len(z), dtype=int)

        def mark(hit: np.ndarray, code: int, where) -> None:
            new = hit & (status == 0)
            status[new], index[new] = code, where[new] if np.ndim(where) else where

        for j, b in enumerate(self._monitored):
            P = _unpack(z[:, b.offset : b.offset + b.size], b.rows)
            fin = np.all(np.isfinite(P), axis=(-2, -1))
            e = np.full(P.shape[:-1], np.nan)
            if fin.any():
                e[fin] = np.linalg.eigvalsh(P[fin])
            # Cholesky of ESCAPE_NORM I - P, then of P, fails exactly when these hold
            mark(~fin | ~(ESCAPE_NORM - e[:, -1] > 0), _ESCAPE, j)
            mark(~(e[:, 0] > 0), _LOST, j)
        if self._domain:
            outs = self.outputs(t, z, p)
            for name in self._domain:
                bad = ~(outs[name] > 0)
                mark(bad.any(axis=-1), _DOMAIN, np.argmax(bad, axis=-1))
        bad = ~np.isfinite(z)
        mark(bad.any(axis=-1), _NON_FINITE, np.argmax(bad, axis=-1))
        return status, index

    def _controller(self, t: float, z: np.ndarray, p, dt: float,
                    method) -> tuple[np.ndarray, np.ndarray | None]:  # fmt: skip
        """The blocks after one step of ``method`` over dt, the signals held (the driver's
        stage arithmetic: z + dt * sum_j a_sj k_j, the zero coefficients skipped), and u when
        the staged step computed it (None: u is ``loop_outputs``')."""
        n = self.n_plant
        if self.loop.controller_rhs is None:  # a stateless controller
            return z[:, n:], None
        u, ks, rhs = self._first_stage(t, z, p)
        for s in range(len(ks), method.stages):
            acc = 0.0
            for j, a in enumerate(method.a[s][:s]):
                if a != 0.0:
                    acc = acc + a * ks[j]
            y = z.copy()
            y[:, n:] = z[:, n:] + dt * acc
            ks.append(np.asarray(rhs(y)))
        acc = 0.0
        for b, k in zip(method.b, ks, strict=True):
            acc = acc + b * k
        return z[:, n:] + dt * acc, u

    def _first_stage(self, t: float, z: np.ndarray, p):
        """``(u, ks, rhs)``: staged, u and ``[k_1]`` from the invariants at the sample (the C's
        ``loop_controller_first``), unstaged None and no stage yet; ``rhs(y)`` the derivatives
        at a later stage's y."""
        m = self.module
        if not self._staged:
            return None, [], lambda y: m.loop_controller_rhs(*self._args(t, y, p))
        inv = np.asarray(getattr(m, LOOP_STAGED.invariants)(*self._args(t, z, p)))
        u, k1 = getattr(m, LOOP_STAGED.first)(inv, *self._args(t, z, p))
        stage = getattr(m, LOOP_STAGED.stage)
        return np.asarray(u), [np.asarray(k1)], lambda y: stage(inv, *self._args(t, y, p))

    def _plant(self, t: float, z: np.ndarray, u: np.ndarray, p, dt: float, substeps: int):
        """The plant and reference model after ``substeps`` RK4 steps over dt, u held."""
        n, h = self.n_plant, dt / substeps
        zp = z.copy()
        for m in range(substeps):
            ts, zs, acc = t + m * h, zp.copy(), 0.0
            kp = None
            for q in range(4):
                if q > 0:
                    zs[:, :n] = zp[:, :n] + (_C4[q] * h) * kp
                kp = np.asarray(self.module.loop_plant_rhs(*self._args(ts + _C4[q] * h, zs, p, u)))
                acc = acc + _B4[q] * kp
            zp[:, :n] = zp[:, :n] + h * acc
        return zp[:, :n]

    def simulate_batch(self, p: np.ndarray | None, z0: np.ndarray, t_out: Sequence[float], *,
                       method: str = "sampled", dt: float, substeps: int = 1,
                       tableau: str = "rk4", entries: int | None = None,
                       outputs: Sequence[str] | None = None) -> BatchRun:  # fmt: skip
        """The sampled-data loop from each row of ``z0`` (B, n_z) with the loop parameters of
        the same row of ``p`` (B, n_p), at the sample times ``t_out`` (on the grid of dt), as
        :meth:`~modelgen.codegen.loop.runtime.CompiledLoop.simulate_batch` records it."""
        if method != "sampled" or not dt > 0 or substeps < 1 or tableau not in INTEGRATORS:
            raise ModelgenError(f"the numpy loop runs method 'sampled' with dt > 0, substeps "
                                f">= 1 and a tableau of {', '.join(INTEGRATORS)}")  # fmt: skip
        t_out = np.asarray(t_out, dtype=float).reshape(-1)
        targets, t0 = grid_steps(t_out, dt), float(t_out[0])
        z = np.array(z0, dtype=float, ndmin=2)
        p = np.array(p, dtype=float, ndmin=2) if self._has_p else None
        names = list(self.names) if outputs is None else list(outputs)
        run = empty_batch(t_out, len(z), z.shape[1] if entries is None else entries,
                          {n: self.sizes[n] for n in names})  # fmt: skip
        with np.errstate(all="ignore"):
            self._start(run, t0, z, p)
            self._steps(run, targets, t0, z, p, dt, substeps, INTEGRATORS[tableau], names)
        run.what = tuple(event_what(self.loop.layout, int(s), int(i))
                         for s, i in zip(run.status, run.index, strict=True))  # fmt: skip
        return run

    def _start(self, run: BatchRun, t0: float, z: np.ndarray, p) -> None:
        """The checks before the first step: the prepared parameters, an event at t0."""
        prepare = getattr(self.module, "prepare", None)
        if prepare is not None and p is not None:
            bad = ~np.all(np.isfinite(np.asarray(prepare(p))), axis=-1)
            run.status[bad] = _SINGULAR
        act = np.nonzero(run.status == 0)[0]
        if len(act):
            self._stop(run, act, *self.classify(t0, z[act], p[act] if p is not None else None),
                       t0)  # fmt: skip

    @staticmethod
    def _stop(run: BatchRun, act: np.ndarray, status: np.ndarray, index: np.ndarray,
              t: float) -> None:  # fmt: skip
        hit = status != 0
        run.status[act[hit]], run.index[act[hit]], run.t_end[act[hit]] = status[hit], index[hit], t

    def _steps(self, run, targets, t0, z, p, dt, substeps, method, names) -> None:
        """Every sample: the step to it for the runs still going, then its row."""
        step, held = 0, None  # held: the outputs of the last row, the next step's u
        for i, target in enumerate(targets):
            while step < target:
                act = np.nonzero(run.status == 0)[0]
                if not len(act):
                    return
                t, za, pa = t0 + step * dt, z[act], p[act] if p is not None else None
                zn = za.copy()
                zn[:, self.n_plant :], u = self._controller(t, za, pa, dt, method)
                if u is None:
                    u = held["u"] if held is not None else self.outputs(t, za, pa)["u"]
                u = np.broadcast_to(u, (len(za), self.sizes["u"]))
                zn[:, : self.n_plant] = self._plant(t, za, np.ascontiguousarray(u), pa, dt,
                                                    substeps)  # fmt: skip
                z[act] = zn
                self._stop(run, act, *self.classify(t + dt, zn, pa), t + dt)
                step, held = step + 1, None
            act = np.nonzero(run.status == 0)[0]
            if not len(act):
                return
            t = t0 + step * dt
            held = self.outputs(t, z[act], p[act] if p is not None else None)
            run.z[i, act] = z[act, : run.z.shape[-1]]
            for n in names:
                run.outputs[n][i, act] = held[n]
            run.t_end[act] = t
