"""A compiled loop module: its driver called from Python through one shared library (ctypes).

:func:`compile_loop` compiles a loop module's C (:func:`~modelgen.codegen.loop.module.
render_loop`) strictly into one shared library; :class:`CompiledLoop` runs its driver
(``<module>_simulate``) on numpy arrays it owns (the trajectory is written by the C into
them, nothing is allocated per step) and exposes the loop functions themselves as a
:class:`~modelgen.codegen.compile.CModule` (for the pointwise checks).
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from modelgen.codegen.compile import CModule, compile_shared
from modelgen.codegen.integrators import INTEGRATORS
from modelgen.codegen.loop.module import output_offsets
from modelgen.codegen.loop.wiring import LoopFunctions
from modelgen.errors import ModelgenError

__all__ = ["METHODS", "STATUS_NAMES", "LoopRun", "CompiledLoop", "compile_loop"]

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


class _Options(ctypes.Structure):
    _fields_ = [("method", ctypes.c_int), ("tableau", ctypes.c_int), ("substeps", ctypes.c_int),
                ("dt", ctypes.c_double), ("rtol", ctypes.c_double), ("atol", ctypes.c_double),
                ("h_max", ctypes.c_double), ("max_steps", ctypes.c_long)]  # fmt: skip


class _Result(ctypes.Structure):
    _fields_ = [("status", ctypes.c_int), ("index", ctypes.c_int), ("t_end", ctypes.c_double),
                ("n_written", ctypes.c_long), ("steps", ctypes.c_long),
                ("rejected", ctypes.c_long), ("rhs_evals", ctypes.c_long),
                ("jac_evals", ctypes.c_long)]  # fmt: skip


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

    @property
    def stopped_early(self) -> bool:
        """The run ended before its last sample time."""
        return self.status != "ok"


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
        L = loop.layout
        offsets = output_offsets(loop)
        self._offsets = offsets
        self.n_out = sum(size for _, size in offsets.values())
        self.work = np.zeros(14 * L.n_z + self.n_out + self._ch_size() + 2 * L.n_z * L.n_z)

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
        self._simulate(p.ctypes.data_as(dbl) if p.size else None, z0.ctypes.data_as(dbl),
                       t_out.size, t_out.ctypes.data_as(dbl), ctypes.byref(opt),
                       self.work.ctypes.data_as(dbl), z_out.ctypes.data_as(dbl),
                       o_out.ctypes.data_as(dbl) if o_out is not None else None,
                       ctypes.byref(res))  # fmt: skip
        return self._run(res, t_out, z_out, o_out)

    def _run(self, res: _Result, t_out: np.ndarray, z_out, o_out) -> LoopRun:
        n = int(res.n_written)
        status = STATUS_NAMES.get(res.status, f"status {res.status}")
        times = t_out[: min(n, t_out.size)]
        if res.status != 0 and n > 0:
            times = np.append(t_out[: n - 1], res.t_end)
        outs = {}
        if o_out is not None:
            outs = {name: o_out[:n, o : o + size] for name, (o, size) in self._offsets.items()}
        stats = {k: int(getattr(res, k)) for k in ("steps", "rejected", "rhs_evals", "jac_evals")}
        return LoopRun(times, z_out[:n], outs, status, int(res.index), float(res.t_end),
                       self._what(res.status, res.index), stats)  # fmt: skip

    def _what(self, status: int, index: int) -> str:
        L = self.loop.layout
        if status in (1, 2):
            blocks = [b.name for b in L.blocks if b.positive_definite]
            return blocks[index] if index < len(blocks) else ""
        if status == 3:
            domains = L.extra("domain")
            return f"{domains[0]}[{index}]" if domains else ""
        if status == 4:
            return L.z_names[index] if index < L.n_z else ""
        return ""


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
