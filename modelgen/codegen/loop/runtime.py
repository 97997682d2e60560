"""A compiled loop module: its driver called from Python through one shared library (ctypes).

:func:`compile_loop` compiles a loop module's C (:func:`~modelgen.codegen.loop.module.
render_loop`) strictly into one shared library; :class:`CompiledLoop` runs its driver
(``<module>_simulate``) on numpy arrays it owns (the trajectory is written by the C into
them, nothing is allocated per step), takes single samples of the sampled-data loop
(``<module>_sample``) and exposes the loop functions themselves as a
:class:`~modelgen.codegen.compile.CModule` (for the pointwise checks).
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from modelgen.codegen.compile import CModule, compile_shared
from modelgen.codegen.integrators import INTEGRATORS
from modelgen.codegen.loop.module import SAMPLE_WORK_ROWS, output_offsets
from modelgen.codegen.loop.wiring import LoopFunctions
from modelgen.errors import ModelgenError

__all__ = ["METHODS", "STATUS_NAMES", "EVENT_STATUSES", "LoopRun", "BatchRun", "CompiledLoop",
           "compile_loop", "empty_batch", "event_what", "grid_steps"]  # fmt: skip

#: The driver's methods by name (``<module>_sim_options_t.method``).
METHODS = {"euler": 0, "heun": 1, "rk4": 2, "dopri5": 10, "rosenbrock": 11, "sampled": 20}
#: The fixed-step methods (their sample times lie on the grid t0 + k dt).
FIXED_METHODS = ("euler", "heun", "rk4", "sampled")
#: The driver's status codes by name; the first four are the verifier's findings
#: (:mod:`modelgen.verify.simulate`), the rest ways a run could not go on.
STATUS_NAMES = {
    0: "ok",
    1: "lost_positive_definiteness",
    2: "finite_escape",
    3: "left_domain",
    4: "non_finite",
    5: "step_too_small",
    6: "step_budget",
    7: "singular_parameters",
    8: "bad_options",
}
_CODES = {name: code for code, name in STATUS_NAMES.items()}
#: The status codes of an event: the run stopped at it and wrote the event's row last.
EVENT_STATUSES = (1, 2, 3, 4)


def event_what(layout, status: int, index: int) -> str:
    """What an event of ``status`` at ``index`` names: the monitored block (1, 2), the domain
    margin (3), the loop state entry (4); "" for the other statuses."""
    if status in (1, 2):
        blocks = [b.name for b in layout.blocks if b.positive_definite]
        return blocks[index] if index < len(blocks) else ""
    if status == 3:
        domains = layout.extra("domain")
        return f"{domains[0]}[{index}]" if domains else ""
    if status == 4:
        return layout.z_names[index] if index < layout.n_z else ""
    return ""


def grid_steps(t_out: Sequence[float], dt: float) -> list[int]:
    """The steps of dt from ``t_out[0]`` to each sample time (the driver's rule: within 1e-6
    of a step); a ModelgenError when one is off the grid or they go back."""
    t0, out = float(t_out[0]), []
    for t in t_out:
        q = (float(t) - t0) / dt
        k = int(np.floor(q + 0.5))
        if abs(q - k) > 1e-6 or (out and k < out[-1]):
            raise ModelgenError(f"sample time {float(t)!r} is not on the grid {t0!r} + k {dt!r}")
        out.append(k)
    return out


class _Options(ctypes.Structure):
    _fields_ = [("method", ctypes.c_int), ("tableau", ctypes.c_int), ("substeps", ctypes.c_int),
                ("dt", ctypes.c_double), ("rtol", ctypes.c_double), ("atol", ctypes.c_double),
                ("h_max", ctypes.c_double), ("max_steps", ctypes.c_long)]  # fmt: skip


class _Result(ctypes.Structure):
    _fields_ = [("status", ctypes.c_int), ("index", ctypes.c_int), ("t_end", ctypes.c_double),
                ("n_written", ctypes.c_long), ("steps", ctypes.c_long),
                ("rejected", ctypes.c_long), ("rhs_evals", ctypes.c_long),
                ("jac_evals", ctypes.c_long)]  # fmt: skip


class _Window(ctypes.Structure):
    _fields_ = [("kind", ctypes.c_int), ("index", ctypes.c_int), ("start", ctypes.c_double),
                ("duration", ctypes.c_double), ("factor", ctypes.c_double)]  # fmt: skip


class _Record(ctypes.Structure):
    _fields_ = [("bad", ctypes.c_long), ("at_fault", ctypes.c_long), ("longest", ctypes.c_long),
                ("first_bad", ctypes.c_double), ("last_bad", ctypes.c_double),
                ("flags", ctypes.c_uint)]  # fmt: skip


def _policy_struct(n_states: int, n_inputs: int) -> type[ctypes.Structure]:
    """``<module>_fault_policy_t`` of a loop with these sizes."""
    dbl = ctypes.c_double
    fields = [
        ("lo", dbl * n_states),
        ("hi", dbl * n_states),
        ("rate", dbl * n_states),
        ("safe_u", dbl * n_inputs),
        ("use_safe", ctypes.c_int),
        ("hold", ctypes.c_long),
    ]
    return type("FaultPolicy", (ctypes.Structure,), {"_fields_": fields})


@dataclass
class LoopRun:
    """A driver run: the rows written (``t``, ``z``, the loop ``outputs`` by name) and how
    it ended. An event's row is the last one (at ``t_end``); ``index`` names the monitored
    block, domain margin or state entry of the event (``what``)."""

    t: np.ndarray
    z: np.ndarray
    outputs: dict[str, np.ndarray]
    status: str
    index: int
    t_end: float
    what: str = ""
    stats: dict[str, int] = field(default_factory=dict)
    #: a run with faults (:meth:`CompiledLoop.simulate_faults`): the fault policy's counts
    faults: dict[str, Any] | None = None

    @property
    def stopped_early(self) -> bool:
        """The run ended before its last sample time."""
        return self.status != "ok"


@dataclass
class BatchRun:
    """Runs of one loop from a batch of starts at the same sample times: per sample time and
    run the recorded loop state entries ``z`` (S, B, k) and ``outputs`` by name (S, B, size),
    NaN from the sample a run did not reach; per run its driver ``status`` code, ``index``,
    ``t_end`` and ``what`` (:func:`event_what`). An event's own row is not kept: ``z`` holds
    the sample times only."""

    t: np.ndarray
    z: np.ndarray
    outputs: dict[str, np.ndarray]
    status: np.ndarray
    index: np.ndarray
    t_end: np.ndarray
    what: tuple[str, ...]

    @property
    def status_names(self) -> tuple[str, ...]:
        """The status of each run by name (:data:`STATUS_NAMES`)."""
        return tuple(STATUS_NAMES.get(int(s), f"status {int(s)}") for s in self.status)


def empty_batch(t_out: np.ndarray, batch: int, entries: int, sizes: dict[str, int]) -> BatchRun:
    """A :class:`BatchRun` of ``batch`` runs with nothing recorded yet (status ok)."""
    S = len(t_out)
    return BatchRun(np.asarray(t_out, dtype=float), np.full((S, batch, entries), np.nan),
                    {k: np.full((S, batch, n), np.nan) for k, n in sizes.items()},
                    np.zeros(batch, dtype=int), np.zeros(batch, dtype=int),
                    np.full(batch, float(t_out[0])), ("",) * batch)  # fmt: skip


class CompiledLoop:
    """A loop module's shared library: ``simulate`` runs its driver, ``functions`` holds the
    loop functions (``functions["loop_rhs"](t, z, p)``)."""

    def __init__(self, path: Path, module: str, loop: LoopFunctions, header: Path) -> None:
        self.loop, self.module = loop, module
        self.functions = CModule(path, module, loop.functions, "double", header)
        self._simulate = getattr(self.functions.lib, f"{module}_simulate")
        dbl = ctypes.POINTER(ctypes.c_double)
        self._simulate.restype = ctypes.c_int
        self._simulate.argtypes = [dbl, dbl, ctypes.c_long, dbl, ctypes.POINTER(_Options), dbl,
                                   dbl, dbl, ctypes.POINTER(_Result)]  # fmt: skip
        self._sample = getattr(self.functions.lib, f"{module}_sample")
        self._sample.restype = ctypes.c_int
        self._sample.argtypes = ([dbl] if loop.layout.n_p else []) + [
            ctypes.c_double, ctypes.c_double, ctypes.c_int, ctypes.c_int, ctypes.c_int,
            dbl, dbl, dbl]  # fmt: skip
        L = loop.layout
        offsets = output_offsets(loop)
        self._offsets = offsets
        self.n_out = sum(size for _, size in offsets.values())
        self.n_work = 14 * L.n_z + self.n_out + self._ch_size() + 2 * L.n_z * L.n_z
        self._Policy = _policy_struct(L.n_states, L.n_inputs)
        self._faults = getattr(self.functions.lib, f"{module}_simulate_faults")
        self._faults.restype = ctypes.c_int
        self._faults.argtypes = [dbl, dbl, ctypes.c_long, dbl, ctypes.POINTER(_Options),
                                 ctypes.POINTER(self._Policy), ctypes.POINTER(_Window),
                                 ctypes.c_int, dbl, dbl, dbl, ctypes.POINTER(_Result),
                                 ctypes.POINTER(_Record)]  # fmt: skip

    def simulate_batch(self, p: np.ndarray, z0: np.ndarray, t_out: Sequence[float], *,
                       entries: int | None = None, outputs: Sequence[str] | None = None,
                       **options) -> BatchRun:  # fmt: skip
        """One driver run per row of ``p`` (B, n_p) and ``z0`` (B, n_z) at the sample times
        ``t_out`` (``options`` as for :meth:`simulate`), gathered into a :class:`BatchRun`
        that keeps the first ``entries`` entries of z (default all) and the ``outputs`` named
        (default all)."""
        L = self.loop.layout
        t_out = np.ascontiguousarray(t_out, dtype=float).reshape(-1)
        k = L.n_z if entries is None else entries
        names = list(self._offsets) if outputs is None else list(outputs)
        out = empty_batch(t_out, len(z0), k, {n: self._offsets[n][1] for n in names})
        what = []
        for b in range(len(z0)):
            run = self.simulate(p[b], z0[b], t_out, outputs=bool(names), **options)
            code = _CODES[run.status]
            rows = len(run.z) - (1 if code in EVENT_STATUSES else 0)
            out.z[:rows, b] = run.z[:rows, :k]
            for n in names:
                out.outputs[n][:rows, b] = run.outputs[n][:rows]
            out.status[b], out.index[b], out.t_end[b] = code, run.index, run.t_end
            what.append(run.what)
        out.what = tuple(what)
        return out

    def sample(self, p: Sequence[float], t: float, z: Sequence[float], dt: float, *,
               tableau: str = "rk4", substeps: int = 1
               ) -> tuple[str, np.ndarray, dict[str, np.ndarray]]:  # fmt: skip
        """One sample of the sampled-data loop in the driver (``<module>_sample``, the step of
        method ``sampled``) from (t, z) at the loop parameters ``p``: its status
        (:data:`STATUS_NAMES`), the loop state at t + dt and the loop outputs at the sample
        by name."""
        L = self.loop.layout
        p = np.ascontiguousarray(p, dtype=float).reshape(-1)
        z_new = np.array(z, dtype=float).reshape(-1)
        if p.size != L.n_p or z_new.size != L.n_z:
            raise ModelgenError(f"{self.module}: p needs {L.n_p} values, z {L.n_z} "
                                f"(got {p.size}, {z_new.size})")  # fmt: skip
        if tableau not in INTEGRATORS:
            raise ModelgenError(f"unknown tableau {tableau!r} (known: {', '.join(INTEGRATORS)})")
        prm = p
        if self.functions.prepare is not None:
            bad, prm = self.functions.prepare(p)
            if bad:
                return "singular_parameters", z_new, {}
        dbl = ctypes.POINTER(ctypes.c_double)
        row, work = np.zeros(self.n_out), np.zeros(SAMPLE_WORK_ROWS * L.n_z)
        head = [prm.ctypes.data_as(dbl)] if L.n_p else []
        code = self._sample(*head, float(t), float(dt), list(INTEGRATORS).index(tableau),
                            int(substeps), 0, z_new.ctypes.data_as(dbl), row.ctypes.data_as(dbl),
                            work.ctypes.data_as(dbl))  # fmt: skip
        outs = {name: row[o : o + size].copy() for name, (o, size) in self._offsets.items()}
        return STATUS_NAMES[int(code)], z_new, outs

    def _ch_size(self) -> int:
        rows = max((b.rows for b in self.loop.layout.blocks if b.positive_definite), default=0)
        return max(1, rows * rows)

    def simulate(self, p: Sequence[float], z0: Sequence[float], t_out: Sequence[float], *,
                 method: str = "rk4", dt: float = 0.0, rtol: float = 1e-6, atol: float = 1e-9,
                 substeps: int = 1, tableau: str = "rk4", h_max: float = 0.0,
                 max_steps: int = 0, outputs: bool = True) -> LoopRun:  # fmt: skip
        """Run the driver from ``z0`` at ``t_out[0]`` over the sample times ``t_out`` (see
        ``<module>_driver.h``); ``p`` is the loop parameter vector."""
        if method not in METHODS:
            raise ModelgenError(f"unknown loop method {method!r} (known: {', '.join(METHODS)})")
        L = self.loop.layout
        dbl = ctypes.POINTER(ctypes.c_double)
        p = np.ascontiguousarray(p, dtype=float).reshape(-1)
        z0 = np.ascontiguousarray(z0, dtype=float).reshape(-1)
        t_out = np.ascontiguousarray(t_out, dtype=float).reshape(-1)
        if p.size != L.n_p or z0.size != L.n_z or t_out.size < 1:
            raise ModelgenError(f"{self.module}: p needs {L.n_p} values, z0 {L.n_z}, t_out one "
                                f"or more (got {p.size}, {z0.size}, {t_out.size})")  # fmt: skip
        rows = t_out.size + 1
        z_out = np.full((rows, L.n_z), np.nan)
        o_out = np.full((rows, self.n_out), np.nan) if outputs else None
        opt = _Options(
            METHODS[method],
            list(INTEGRATORS).index(tableau),
            int(substeps),
            float(dt),
            float(rtol),
            float(atol),
            float(h_max),
            int(max_steps),
        )
        res = _Result()
        # a workspace per call: ctypes lets other threads run meanwhile (one shared array
        # made concurrent runs of one library overwrite each other's stages)
        work = np.zeros(self.n_work)
        self._simulate(p.ctypes.data_as(dbl) if p.size else None, z0.ctypes.data_as(dbl),
                       t_out.size, t_out.ctypes.data_as(dbl), ctypes.byref(opt),
                       work.ctypes.data_as(dbl), z_out.ctypes.data_as(dbl),
                       o_out.ctypes.data_as(dbl) if o_out is not None else None,
                       ctypes.byref(res))  # fmt: skip
        return self._run(res, t_out, z_out, o_out)

    def simulate_faults(self, p: Sequence[float], z0: Sequence[float], t_out: Sequence[float],
                        *, windows: Sequence[Any] = (), policy: Any = None,
                        input_names: Sequence[str] = (), dt: float, substeps: int = 1,
                        tableau: str = "rk4", outputs: bool = True) -> LoopRun:  # fmt: skip
        """The sampled-data method with injected faults (``windows``: :class:`~modelgen.
        controllers.faults.FaultWindow` s, a sensor one naming a plant state, a drop one an
        input of ``input_names``) under the fault ``policy`` (a :class:`~modelgen.
        controllers.faults.FaultPolicy` over the plant states; None: the law without one);
        the run's ``faults`` holds the policy's counts (``<module>_fault_record_t``)."""
        L = self.loop.layout
        dbl = ctypes.POINTER(ctypes.c_double)
        p, z0, t_out = (np.ascontiguousarray(v, dtype=float).reshape(-1) for v in (p, z0, t_out))
        if p.size != L.n_p or z0.size != L.n_z or t_out.size < 1:
            raise ModelgenError(f"{self.module}: p needs {L.n_p} values, z0 {L.n_z}, t_out one "
                                f"or more (got {p.size}, {z0.size}, {t_out.size})")  # fmt: skip
        wins = (_Window * max(1, len(windows)))(*self._windows(windows, input_names))
        pol = self._policy(policy) if policy is not None else None
        z_out = np.full((t_out.size + 1, L.n_z), np.nan)
        o_out = np.full((t_out.size + 1, self.n_out), np.nan) if outputs else None
        opt = _Options(METHODS["sampled"], list(INTEGRATORS).index(tableau), int(substeps),
                       float(dt), 0.0, 0.0, 0.0, 0)  # fmt: skip
        res, rec, work = _Result(), _Record(), np.zeros(self.n_work)
        self._faults(p.ctypes.data_as(dbl) if p.size else None, z0.ctypes.data_as(dbl),
                     t_out.size, t_out.ctypes.data_as(dbl), ctypes.byref(opt),
                     ctypes.byref(pol) if pol is not None else None, wins, len(windows),
                     work.ctypes.data_as(dbl), z_out.ctypes.data_as(dbl),
                     o_out.ctypes.data_as(dbl) if o_out is not None else None,
                     ctypes.byref(res), ctypes.byref(rec))  # fmt: skip
        run = self._run(res, t_out, z_out, o_out)
        run.faults = {k: (rec.flags if k == "flags" else getattr(rec, k)) for k, _ in
                      _Record._fields_}  # fmt: skip
        return run

    def _windows(self, windows: Sequence[Any], input_names: Sequence[str]) -> list[_Window]:
        """The C windows of fault windows: a sensor's plant state, a drop's input, by index."""
        from modelgen.controllers.faults import FAULT_KINDS

        states = list(self.loop.layout.z_names[: self.loop.layout.n_states])
        out = []
        for w in windows:
            names = states if w.on_sensor else list(input_names)
            if w.signal not in names:
                what = "plant state" if w.on_sensor else "input"
                raise ModelgenError(
                    f"{self.module}: fault {w.name!r}: {w.signal!r} is no "
                    f"{what} of the loop ({', '.join(names) or 'none'})"
                )
            out.append(_Window(FAULT_KINDS[w.kind], names.index(w.signal), float(w.start),
                               float(w.duration), float(w.factor)))  # fmt: skip
        return out

    def _policy(self, policy: Any):
        """The C policy of a FaultPolicy over the plant states (no range: lo = hi = 0; no
        rate bound: 0; no safe output: the last good input)."""
        L = self.loop.layout
        if policy.n_measured != L.n_states:
            raise ModelgenError(
                f"{self.module}: the fault policy measures {policy.n_measured} "
                f"entries, the loop's plant has {L.n_states} states"
            )
        es = policy.entries
        safe = policy.safe_output
        if safe is not None and len(safe) != L.n_inputs:
            raise ModelgenError(f"{self.module}: safe_output needs {L.n_inputs} entries")
        vec = ctypes.c_double * L.n_states
        return self._Policy(
            vec(*[e.lo if e.has_range else 0.0 for e in es]),
            vec(*[e.hi if e.has_range else 0.0 for e in es]),
            vec(*[e.rate if e.has_rate else 0.0 for e in es]),
            (ctypes.c_double * L.n_inputs)(*(safe or [0.0] * L.n_inputs)),
            int(safe is not None), int(policy.hold_samples),
        )  # fmt: skip

    def _run(self, res: _Result, t_out: np.ndarray, z_out, o_out) -> LoopRun:
        n = int(res.n_written)
        if res.status not in STATUS_NAMES:
            raise ModelgenError(f"{self.module}_simulate returned an unknown status {res.status}")
        status = STATUS_NAMES[res.status]
        times = t_out[: min(n, t_out.size)]
        if res.status in EVENT_STATUSES and n > 0:  # the event's row is the last
            times = np.append(t_out[: n - 1], res.t_end)
        outs = {}
        if o_out is not None:
            outs = {name: o_out[:n, o : o + size] for name, (o, size) in self._offsets.items()}
        stats = {k: int(getattr(res, k)) for k in ("steps", "rejected", "rhs_evals", "jac_evals")}
        return LoopRun(times, z_out[:n], outs, status, int(res.index), float(res.t_end),
                       self._what(res.status, res.index), stats)  # fmt: skip

    def _what(self, status: int, index: int) -> str:
        return event_what(self.loop.layout, status, index)


def compile_loop(
    files: dict[str, str],
    module: str,
    loop: LoopFunctions,
    workdir: str | Path,
    *,
    compiler: str = "gcc",
    extra_flags: Sequence[str] = ("-O2",),
) -> CompiledLoop:
    """Write a rendered loop module's C files into ``workdir``, compile them strictly into one
    shared library and load it."""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    for rel, text in files.items():
        if rel.endswith((".c", ".h")):
            (workdir / Path(rel).name).write_text(text)
    sources = [workdir / f"{module}.c", workdir / f"{module}_driver.c"]
    lib = compile_shared(sources, workdir / f"lib{module}_{compiler}.so", compiler=compiler,
                         include_dirs=[workdir], extra_flags=extra_flags)  # fmt: skip
    return CompiledLoop(lib, module, loop, workdir / f"{module}.h")
