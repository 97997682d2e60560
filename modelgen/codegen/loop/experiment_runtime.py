"""A compiled sampled-data experiment, called through ctypes on caller-owned numpy arrays.

:func:`compile_experiment` writes an :class:`~modelgen.codegen.loop.experiment.
ExperimentSource` into a folder, compiles it strictly into one shared library and loads it as
a :class:`CompiledExperiment`:

* :meth:`CompiledExperiment.simulate`: one run (a noise seed, an initial state, the plant's
  and the firmware's parameters, injected faults), every row recorded;
* :meth:`CompiledExperiment.simulate_batch`: many runs in one call (seeds, initial states,
  plant parameters per run), the rows the caller asks for;
* :meth:`CompiledExperiment.replay`: the firmware step on given readings (and, given states,
  the plant's sub-steps): the per-sample work alone.

The C allocates nothing: the delay line and every row live in arrays this module allocates
once per call.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from modelgen.codegen.compile import compile_shared
from modelgen.codegen.loop.experiment import ExperimentSource
from modelgen.errors import ModelgenError

__all__ = [
    "fault_windows",
    "ROWS",
    "STATUS",
    "ExperimentRig",
    "ExperimentRows",
    "CompiledExperiment",
    "compile_experiment",
]

#: The recorded arrays of a run, in ``*_rows_t`` order, with their width's size attribute.
ROWS = (
    ("x", "n_plant"),
    ("meas", "n_meas"),
    ("ctrl", "n_ctrl"),
    ("cmd", "n_cmd"),
    ("act", "n_act"),
    ("thrust", "n_act"),
    ("xdot", "n_plant"),
    ("sig", "n_sig"),
)
#: The driver's status codes.
STATUS = {0: "ok", 4: "non_finite", 7: "singular_parameters", 8: "bad_options", 9: "stopped"}
_DBL = ctypes.POINTER(ctypes.c_double)


@dataclass(frozen=True)
class ExperimentRig:
    """The run-time rig of the driver: loop period, samples, plant sub-steps, link delay and,
    per measured channel, the instrument's rate (<= 0: every sample), step and noise."""

    dt: float
    n_samples: int
    plant_substeps: int
    delay: int
    rate: tuple[float, ...]
    quantum: tuple[float, ...]
    noise: tuple[float, ...]

    @classmethod
    def of(cls, rig, measured: Sequence[str], n_samples: int | None = None) -> ExperimentRig:
        """From a :class:`~modelgen.controllers.sampled.Rig` for the law's measured states."""
        chans = dict((s, (inst, rate)) for s, inst, rate in rig.sampling())
        picked = [chans[s] for s in measured]
        return cls(
            rig.dt,
            rig.n_samples if n_samples is None else n_samples,
            rig.plant_substeps,
            rig.delay.samples,
            tuple(r for _, r in picked),
            tuple(i.quantum for i, _ in picked),
            tuple(i.noise_std for i, _ in picked),
        )


@dataclass
class ExperimentRows:
    """A run's rows (``x``, ``meas``, ``ctrl``, ``cmd``, ``act``, ``thrust``, ``xdot``,
    ``sig``; absent when not recorded) and how it ended."""

    rows: dict[str, np.ndarray]
    status: str
    index: int
    n_written: int
    t_end: float


class _Window(ctypes.Structure):
    _fields_ = [("kind", ctypes.c_int), ("index", ctypes.c_int), ("start", ctypes.c_double),
                ("duration", ctypes.c_double), ("factor", ctypes.c_double)]  # fmt: skip


#: One C fault window: kind code, channel or actuator index, start, duration, factor.
Window = tuple[int, int, float, float, float]


def fault_windows(windows: Sequence, measured: Sequence[str],
                  actuators: Sequence[str]) -> list[Window]:  # fmt: skip
    """The driver's windows of :class:`~modelgen.controllers.faults.FaultWindow` s: a sensor
    fault's channel is its plant state's place in ``measured``, a drop's its actuator's in
    ``actuators``; a name that is neither is a ModelgenError."""
    from modelgen.controllers.faults import FAULT_KINDS

    out = []
    for w in windows:
        names = list(measured if w.on_sensor else actuators)
        if w.signal not in names:
            what = "measured state" if w.on_sensor else "actuator"
            raise ModelgenError(f"fault {w.name!r}: {w.signal!r} is no {what} of the "
                                f"experiment ({', '.join(names)})")  # fmt: skip
        out.append((FAULT_KINDS[w.kind], names.index(w.signal), float(w.start),
                    float(w.duration), float(w.factor)))  # fmt: skip
    return out


def _structs(n_meas: int):
    class Rig(ctypes.Structure):
        _fields_ = [
            ("dt", ctypes.c_double),
            ("n_samples", ctypes.c_long),
            ("plant_substeps", ctypes.c_int),
            ("delay", ctypes.c_int),
            ("rate", ctypes.c_double * n_meas),
            ("quantum", ctypes.c_double * n_meas),
            ("noise", ctypes.c_double * n_meas),
        ]

    class Rows(ctypes.Structure):
        _fields_ = [(name, _DBL) for name, _ in ROWS]

    class Result(ctypes.Structure):
        _fields_ = [
            ("status", ctypes.c_int),
            ("index", ctypes.c_int),
            ("n_written", ctypes.c_long),
            ("t_end", ctypes.c_double),
        ]

    return Rig, Rows, Result


def _ptr(a: np.ndarray | None):
    return None if a is None else a.ctypes.data_as(_DBL)


class CompiledExperiment:
    """An experiment's shared library (see the module docstring)."""

    def __init__(self, path: Path, source: ExperimentSource) -> None:
        self.source = source
        self.lib = ctypes.CDLL(str(path))
        self._Rig, self._Rows, self._Result = _structs(source.n_meas)
        m = source.module
        self._simulate = getattr(self.lib, f"{m}_simulate")
        self._simulate.argtypes = [
            ctypes.POINTER(self._Rig),
            _DBL,
            _DBL,
            _DBL,
            ctypes.c_uint64,
            _DBL,
            ctypes.POINTER(self._Rows),
            ctypes.POINTER(self._Result),
        ]
        self._batch = getattr(self.lib, f"{m}_simulate_batch")
        self._batch.argtypes = [
            ctypes.POINTER(self._Rig),
            ctypes.c_long,
            _DBL,
            ctypes.c_long,
            _DBL,
            ctypes.c_long,
            _DBL,
            ctypes.c_long,
            ctypes.POINTER(ctypes.c_uint64),
            _DBL,
            ctypes.POINTER(self._Rows),
            ctypes.POINTER(self._Result),
        ]
        self._faults = getattr(self.lib, f"{m}_simulate_faults")
        self._faults.argtypes = [*self._simulate.argtypes, ctypes.POINTER(_Window), ctypes.c_int]
        self._faults.restype = ctypes.c_int
        self._replay = getattr(self.lib, f"{m}_replay")
        self._replay.argtypes = [
            ctypes.POINTER(self._Rig),
            _DBL,
            _DBL,
            ctypes.c_long,
            _DBL,
            _DBL,
            _DBL,
            _DBL,
            _DBL,
            _DBL,
            _DBL,
        ]
        for fn in (self._simulate, self._batch, self._replay):
            fn.restype = ctypes.c_int

    def _rig(self, rig: ExperimentRig):
        n = self.source.n_meas
        if not (len(rig.rate) == len(rig.quantum) == len(rig.noise) == n):
            raise ModelgenError(f"{self.source.module}: the rig needs {n} channels")
        vec = ctypes.c_double * n
        return self._Rig(
            rig.dt,
            rig.n_samples,
            rig.plant_substeps,
            rig.delay,
            vec(*rig.rate),
            vec(*rig.quantum),
            vec(*rig.noise),
        )

    def _vec(self, v, size: int, what: str, runs: int | None = None) -> np.ndarray:
        a = np.ascontiguousarray(v, dtype=float)
        shape = (size,) if runs is None else (runs, size)
        if a.shape != shape:
            raise ModelgenError(f"{self.source.module}: {what} needs shape {shape}, got {a.shape}")
        return a

    def _z0(self, x0, runs: int | None = None) -> np.ndarray:
        """The loop state from plant initial states (the controller's part unused: zero)."""
        s = self.source
        x0 = np.atleast_2d(np.asarray(x0, dtype=float))
        z0 = np.zeros((x0.shape[0], s.n_z))
        z0[:, : x0.shape[1]] = x0
        return z0[0] if runs is None else self._vec(z0, s.n_z, "x0", runs)

    def simulate(
        self,
        rig: ExperimentRig,
        p,
        fw,
        x0,
        seed: int,
        record: Sequence[str] = tuple(n for n, _ in ROWS),
        faults: Sequence[Window] = (),
    ) -> ExperimentRows:
        """One run (see ``*_simulate`` in the header): ``p`` the loop's parameter vector,
        ``fw`` the firmware's values, ``x0`` the plant's initial state (plant and reference
        model), ``seed`` the noise seed; the rows named in ``record``; ``faults``: injected
        fault windows (kind code, channel or actuator index, start, duration, factor:
        ``*_simulate_faults``, :func:`fault_windows`)."""
        s = self.source
        p, fw = self._vec(p, s.n_p, "p"), self._vec(fw, s.n_fw, "fw")
        z0 = self._z0(x0)
        rows = {n: np.full((rig.n_samples, getattr(s, w)), np.nan) for n, w in ROWS if n in record}
        work = np.zeros(max(1, (rig.delay + 1) * s.n_meas))
        res = self._Result()
        args = [
            ctypes.byref(self._rig(rig)),
            _ptr(p),
            _ptr(fw),
            _ptr(z0),
            int(seed) & ((1 << 64) - 1),
            _ptr(work),
            ctypes.byref(self._Rows(*(_ptr(rows.get(n)) for n, _ in ROWS))),
            ctypes.byref(res),
        ]
        if faults:
            wins = (_Window * len(faults))(*(_Window(*w) for w in faults))
            self._faults(*args, wins, len(faults))
        else:
            self._simulate(*args)
        n = int(res.n_written)
        return ExperimentRows(
            {k: v[:n] for k, v in rows.items()},
            STATUS.get(res.status, f"status {res.status}"),
            int(res.index),
            n,
            float(res.t_end),
        )

    def simulate_batch(
        self,
        rig: ExperimentRig,
        p,
        fw,
        x0,
        seeds: Sequence[int],
        record: Sequence[str] = ("x", "cmd", "act"),
    ) -> tuple[dict, list]:
        """Runs with per-run ``seeds``, plant initial states ``x0`` (rows, or one for all)
        and loop parameter vectors ``p`` (rows, or one for all), the same firmware values
        ``fw``: ``({row name: array (runs, n_samples, width)}, [(status, index, n_written,
        t_end)] per run)``. Rows past a run's ``n_written`` are NaN."""
        s = self.source
        seeds = np.ascontiguousarray([int(v) & ((1 << 64) - 1) for v in seeds], dtype=np.uint64)
        n = len(seeds)
        p = np.asarray(p, dtype=float)
        p_stride = s.n_p if p.ndim == 2 else 0
        p = self._vec(p, s.n_p, "p", n if p.ndim == 2 else None)
        fw = self._vec(fw, s.n_fw, "fw")
        x0 = np.asarray(x0, dtype=float)
        z0 = self._z0(x0, n) if x0.ndim == 2 else self._z0(x0)
        rows = {
            k: np.full((n, rig.n_samples, getattr(s, w)), np.nan) for k, w in ROWS if k in record
        }
        res = (self._Result * n)()
        work = np.zeros(max(1, (rig.delay + 1) * s.n_meas))
        self._batch(
            ctypes.byref(self._rig(rig)),
            n,
            _ptr(p),
            p_stride,
            _ptr(fw),
            0,
            _ptr(z0),
            s.n_z if z0.ndim == 2 else 0,
            seeds.ctypes.data_as(ctypes.POINTER(ctypes.c_uint64)),
            _ptr(work),
            ctypes.byref(self._Rows(*(_ptr(rows.get(k)) for k, _ in ROWS))),
            res,
        )
        out = [
            (
                STATUS.get(r.status, f"status {r.status}"),
                int(r.index),
                int(r.n_written),
                float(r.t_end),
            )
            for r in res
        ]
        return rows, out

    def replay(self, rig: ExperimentRig, p, fw, meas, sig, x=None) -> dict[str, np.ndarray]:
        """The firmware step on readings ``meas`` and signals ``sig`` (one row per sample), from
        its initial state: ``ctrl``, ``cmd``, ``act``; given plant states ``x``, also the
        state after each sample's sub-steps (``x_next``)."""
        s = self.source
        meas = np.ascontiguousarray(meas, dtype=float)
        sig = np.ascontiguousarray(sig, dtype=float)
        n = meas.shape[0]
        if meas.shape != (n, s.n_meas) or sig.shape != (n, s.n_sig):
            raise ModelgenError(
                f"{s.module}: replay needs meas (n, {s.n_meas}), sig (n, {s.n_sig})"
            )
        out = {
            k: np.empty((n, getattr(s, w)))
            for k, w in (("ctrl", "n_ctrl"), ("cmd", "n_cmd"), ("act", "n_act"))
        }
        xs = None if x is None else np.ascontiguousarray(x, dtype=float)
        if xs is not None:
            out["x_next"] = np.empty((n, s.n_plant))
        status = self._replay(
            ctypes.byref(self._rig(rig)),
            _ptr(self._vec(p, s.n_p, "p")),
            _ptr(self._vec(fw, s.n_fw, "fw")),
            n,
            _ptr(meas),
            _ptr(sig),
            _ptr(xs),
            _ptr(out["ctrl"]),
            _ptr(out["cmd"]),
            _ptr(out["act"]),
            _ptr(out.get("x_next")),
        )
        if status != 0:
            raise ModelgenError(f"{s.module}: replay: {STATUS.get(status, status)}")
        return out


def compile_experiment(
    source: ExperimentSource,
    workdir: str | Path,
    *,
    compiler: str = "gcc",
    extra_flags: Sequence[str] = ("-O2",),
) -> CompiledExperiment:
    """Write the experiment's C into ``workdir``, compile it with the strict flags (and the
    float ones for a float firmware) into one shared library and load it."""
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    for name, text in source.files.items():
        (workdir / name).write_text(text)
    lib = compile_shared(
        [workdir / n for n in source.sources],
        workdir / f"lib{source.module}_{source.real}_{compiler}.so",
        compiler=compiler,
        include_dirs=[workdir],
        precision=source.real,
        extra_flags=extra_flags,
    )
    return CompiledExperiment(lib, source)
