"""The C driver: one compiled program that runs a batch of sampled-data closed loops.

The driver is C99 written for one case from its declarations (signals by role, state blocks,
run-time parameters, gain and domain functions) and linked with the generated C of the plant,
the reference generator and the controller (the files ``modelgen build`` writes). Per sample
it runs exactly the loop of :mod:`modelgen.verify.sweep.batch` (controller ``*_init`` once,
``*_step`` every dt, the plant and the reference ODE by one RK4 step with u held, the monitor
after every step) and records the plant state, reference, u and gain at the metric samples;
:func:`~modelgen.verify.sweep.batch.sampled_rows` turns those into metrics, the same function
as for numpy. No Python runs inside the batch.

Positive definiteness is checked with Cholesky factorisations (P and ESCAPE_NORM I - P), the
same decisions as the eigenvalue tests of the numpy path except exactly at the boundary.
"""

from __future__ import annotations

import ctypes
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import sympy as sp

from modelgen.controllers.base import CONTROL_FUNCTION, Role, initial_value_field
from modelgen.errors import ModelgenError
from modelgen.verify.closed_loop import ControllerCase, ScenarioSetup
from modelgen.verify.simulate import ESCAPE_NORM
from modelgen.verify.sweep.batch import STATUSES, Sampled, sample_steps

__all__ = ["CDriver", "unsupported", "build_driver", "find_driver_compiler", "DRIVER_COMPILERS"]

#: The compilers tried, in order, for the driver.
DRIVER_COMPILERS = ("gcc", "clang")

_ROLE_VAR = {
    Role.PLANT_STATE: "x",
    Role.PLANT_OUTPUT: "y",
    Role.REFERENCE: "xr",
    Role.REFERENCE_DOT: "xrd",
    Role.REFERENCE_DDOT: "xrdd",
    Role.REFERENCE_DDDOT: "xrddd",
    Role.TIME: "tt",
}


def find_driver_compiler() -> str | None:
    """The first of :data:`DRIVER_COMPILERS` on this machine, or None."""
    from modelgen.codegen.compile import find_compiler

    return next((cc for cc in DRIVER_COMPILERS if find_compiler(cc) is not None), None)


def _lit(v: float) -> str:
    return repr(float(v))


def unsupported(scenario) -> str | None:
    """Why the C driver cannot run this scenario's cases (the numpy path then does), or
    None."""
    dist = scenario.disturbance
    if dist is not None and any(sp.sympify(e).free_symbols for e in dist.exprs):
        return "the disturbance varies with t (the C driver takes a constant one)"
    return None


def _source(
    setup: ScenarioSetup,
    case: ControllerCase,
    plant: str,
    ref: str,
    plant_fns,
) -> str:
    """The driver's C text for one case."""
    model, ctrl = setup.model, case.module
    n, m = model.n_states, model.n_inputs
    ode = setup.reference.is_ode
    nr = len(setup.xr0)
    dist = (
        [float(e) for e in setup.scenario.disturbance.exprs]
        if (setup.scenario.disturbance is not None and len(setup.scenario.disturbance))
        else [0.0]
    )
    dist = dist if model.n_disturbances else [0.0]
    roles = {r for _, r in case.signal_roles}
    blocks = case.block_slices
    rhs = next(f for f in plant_fns if f.name == "rhs")
    has_p = any(a.name == "p" for a in rhs.inputs)
    np_ = len(model.parameters)
    # the generated plant takes its parameters prepared (<model>_prepare fills the struct)
    prm_t = f"{plant}_params_t" if has_p else "real"
    lines = [
        "/* modelgen sweep driver for case " + case.name + ": GENERATED, do not edit. */",
        "#include <math.h>",
        "#include <stddef.h>",
        f'#include "{plant}.h"',
        f'#include "{ref}.h"',
        f'#include "{ctrl}.h"',
        "",
        f"typedef {ctrl}_real real;",
        "",
        "/* The one place the driver calls the generated plant. */",
        f"static void plant_rhs(const real *x, const real *u, const real *d, const {prm_t} *p, "
        "real *xdot)",
        "{",
        "    (void)p;" if not has_p else "",
        f"    (void){plant}_rhs({', '.join({'x': 'x', 'u': 'u', 'd': 'd', 'p': 'p'}[a.name] for a in rhs.inputs)}, xdot);",  # noqa: E501
        "}",
        "",
    ]
    if Role.PLANT_OUTPUT in roles:
        out = next(f for f in plant_fns if f.name == "output")
        args = ", ".join({"x": "x", "u": "u", "d": "d", "p": "p"}[a.name] for a in out.inputs)
        lines += [
            "static void plant_output(const real *x, const real *u, const real *d, "
            f"const {prm_t} *p, real *y)",
            "{",
            "    (void)p;" if not has_p else "",
            f"    (void){plant}_output({args}, y);",
            "}",
            "",
        ]
    monitored = case.monitor.blocks if case.monitor is not None else ()
    lines += (
        []
        if not monitored
        else [
            "/* 1 when the packed symmetric n x n matrix s * I + sign * A is positive definite. */",
            "static int chol_pd(const real *packed, int n, real s, real sign)",
            "{",
            "    real a[64];",
            "    int i, j, k, idx = 0;",
            "    for (i = 0; i < n; ++i) {",
            "        for (j = i; j < n; ++j) {",
            "            a[i * n + j] = a[j * n + i] = sign * packed[idx++] + (i == j ? s : 0);",
            "        }",
            "    }",
            "    for (j = 0; j < n; ++j) {",
            "        real d = a[j * n + j];",
            "        for (k = 0; k < j; ++k) d -= a[j * n + k] * a[j * n + k];",
            "        if (!(d > 0)) return 0;",
            "        d = sqrt(d);",
            "        a[j * n + j] = d;",
            "        for (i = j + 1; i < n; ++i) {",
            "            real v = a[i * n + j];",
            "            for (k = 0; k < j; ++k) v -= a[i * n + k] * a[j * n + k];",
            "            a[i * n + j] = v / d;",
            "        }",
            "    }",
            "    return 1;",
            "}",
            "",
        ]
    )
    lines += [
        "static int finite(const real *v, int n)",
        "{",
        "    int i;",
        "    real s = 0;",
        "    for (i = 0; i < n; ++i) s += v[i] * 0;",
        "    return s == 0;",
        "}",
        "",
    ]
    for _, mon in case.monitor.blocks if case.monitor is not None else ():
        if mon.n > 8:
            raise ModelgenError(f"case {case.name}: a monitored block larger than 8 x 8")

    def arg(name: str) -> str:
        for sig, role in case.signal_roles:
            if sig == name:
                return _ROLE_VAR[role]
        for b, _, _ in blocks:
            if b == name:
                return f"st.{b}"
        if name in case.params:
            return f"pv_{name}"
        raise ModelgenError(f"case {case.name}: argument {name!r} has no source in the driver")

    def callf(fn: str, out: str) -> str:
        return f"(void){ctrl}_{fn}({', '.join(arg(a) for a in case.arguments[fn])}, {out});"

    gain = case.gain_function
    gsize = 0
    if gain is not None:
        g = next(f for f in case.functions if f.name == gain)
        gsize = g.outputs[0].size
    domain = case.domain_function
    dsize = next(f for f in case.functions if f.name == domain).outputs[0].size if domain else 0
    sig_args = ", ".join(_ROLE_VAR[r] for _, r in case.signal_roles)
    body = [
        "int sweep_run(int batch, int steps, real dt, int n_rec, const int *rec,",
        "              const real *x0, const real *p, real *X, real *XR, real *U, real *K,",
        "              signed char *status, real *t_end)",
        "{",
        f"    const real d[{len(dist)}] = {{ {', '.join(_lit(v) for v in dist)} }};",
        f"    const real xr_init[{max(nr, 1)}] = {{ {', '.join(_lit(v) for v in setup.xr0)} }};",
        f"    const real u_zero[{m}] = {{ 0 }};",
        f"    {ctrl}_params_t prm;" if blocks else "",
        "    int b;",
    ]
    for name, vals in case.params.items():
        body.append(f"    const real pv_{name}[{len(vals)}] = {{ {', '.join(map(_lit, vals))} }};")
    if blocks:
        for name, vals in case.params.items():
            body.append(
                f"    {{ int i; for (i = 0; i < {len(vals)}; ++i) prm.{name}[i] = pv_{name}[i]; }}"
            )
        for bname, vals in case.init.items():
            fld = initial_value_field(bname)
            body.append(
                f"    {{ const real v[{len(vals)}] = {{ {', '.join(map(_lit, vals))} }}; "
                f"int i; for (i = 0; i < {len(vals)}; ++i) prm.{fld}[i] = v[i]; }}"
            )
    body += [
        "    (void)u_zero; (void)xr_init; (void)p; (void)K;",
        "    for (b = 0; b < batch; ++b) {",
        f"        real x[{n}], xr[{max(nr, 1)}], xrd[{max(nr, 1)}], xrdd[{max(nr, 1)}], "
        f"xrddd[{max(nr, 1)}], y[{max(len(model.outputs), 1)}], tt[1];",
        f"        real u[{m}], k1[{n}], k2[{n}], k3[{n}], k4[{n}], tmp[{n}];",
        f"        real r1[{max(nr, 1)}], r2[{max(nr, 1)}], r3[{max(nr, 1)}], r4[{max(nr, 1)}], "
        f"rt[{max(nr, 1)}];",
        f"        const real *praw = {'p + (size_t)b * ' + str(np_) if np_ else 'NULL'};",
        f"        {plant}_params_t prm_b;" if has_p else "",
        f"        const {prm_t} *pb = {'&prm_b' if has_p else 'praw'};",
        f"        {ctrl}_state_t st;" if blocks else "",
        "        int k, i, j = 0, code = 0;",
        "        (void)pb; (void)praw; (void)y; (void)xrd; (void)xrdd; (void)xrddd; (void)tt;",
        "        (void)r1; (void)r2; (void)r3; (void)r4; (void)rt;",
        f"        for (i = 0; i < {n}; ++i) x[i] = x0[(size_t)b * {n} + i];",
        f"        for (i = 0; i < {nr}; ++i) xr[i] = xr_init[i];",
        f"        {ctrl}_init(&st, &prm);" if blocks else "",
        "        status[b] = 0;",
        (f"        if ({plant}_prepare(praw, &prm_b)) {{ status[b] = "
         f"{STATUSES.index('integration_failed')}; continue; }}") if has_p else "",
        "        t_end[b] = steps * dt;",
        "        for (k = 0; k <= steps; ++k) {",
        "            const real t = k * dt;",
        "            tt[0] = t;",
    ]
    if ode:
        body.append(f"            (void){ref}_reference_rhs(xr, xrd);")
        if Role.REFERENCE_DDOT in roles:
            body.append(f"            (void){ref}_reference_ddot(xr, xrdd);")
    else:
        body.append(f"            (void){ref}_reference_0(tt, xr);")
        body.append(f"            (void){ref}_reference_1(tt, xrd);")
        if Role.REFERENCE_DDOT in roles or Role.REFERENCE_DDDOT in roles:
            body.append(f"            (void){ref}_reference_2(tt, xrdd);")
        if Role.REFERENCE_DDDOT in roles:
            body.append(f"            (void){ref}_reference_3(tt, xrddd);")
    if Role.PLANT_OUTPUT in roles:
        body.append("            plant_output(x, u_zero, d, pb, y);")
    if gain is not None:  # the gain at the sample's state, before the step moves it
        body += [
            "            if (j < n_rec && rec[j] == k) {",
            f"                {callf(gain, f'K + ((size_t)j * (size_t)batch + (size_t)b) * {gsize}')}",  # noqa: E501
            "            }",
        ]
    if blocks:
        body += [
            f"            if (k == steps) {callf(CONTROL_FUNCTION, 'u')}",
            f"            else (void){ctrl}_step(&st, &prm, {sig_args}, dt, u);",
        ]
    else:
        body.append(f"            {callf(CONTROL_FUNCTION, 'u')}")
    body += [
        "            if (j < n_rec && rec[j] == k) {",
        "                const size_t at = (size_t)j * (size_t)batch + (size_t)b;",
        f"                for (i = 0; i < {n}; ++i) X[at * {n} + i] = x[i];",
        f"                for (i = 0; i < {nr}; ++i) XR[at * {nr} + i] = xr[i];",
        f"                for (i = 0; i < {m}; ++i) U[at * {m} + i] = u[i];",
    ]
    body += [
        "                ++j;",
        "            }",
        "            if (k == steps) break;",
        "            /* the plant over [t, t + dt] with u held: one RK4 step */",
        "            plant_rhs(x, u, d, pb, k1);",
        f"            for (i = 0; i < {n}; ++i) tmp[i] = x[i] + dt / 2 * k1[i];",
        "            plant_rhs(tmp, u, d, pb, k2);",
        f"            for (i = 0; i < {n}; ++i) tmp[i] = x[i] + dt / 2 * k2[i];",
        "            plant_rhs(tmp, u, d, pb, k3);",
        f"            for (i = 0; i < {n}; ++i) tmp[i] = x[i] + dt * k3[i];",
        "            plant_rhs(tmp, u, d, pb, k4);",
        f"            for (i = 0; i < {n}; ++i) x[i] = x[i] + dt / 6 * (k1[i] + 2 * k2[i] + "
        "2 * k3[i] + k4[i]);",
    ]
    if ode:
        body += [
            f"            for (i = 0; i < {nr}; ++i) r1[i] = xrd[i];",
            f"            for (i = 0; i < {nr}; ++i) rt[i] = xr[i] + dt / 2 * r1[i];",
            f"            (void){ref}_reference_rhs(rt, r2);",
            f"            for (i = 0; i < {nr}; ++i) rt[i] = xr[i] + dt / 2 * r2[i];",
            f"            (void){ref}_reference_rhs(rt, r3);",
            f"            for (i = 0; i < {nr}; ++i) rt[i] = xr[i] + dt * r3[i];",
            f"            (void){ref}_reference_rhs(rt, r4);",
            f"            for (i = 0; i < {nr}; ++i) xr[i] = xr[i] + dt / 6 * (r1[i] + 2 * r2[i] "
            "+ 2 * r3[i] + r4[i]);",
        ]
    # the monitor, in the order of batch._classify: blocks, domain, non-finite
    esc, lost = STATUSES.index("finite_escape"), STATUSES.index("lost_positive_definiteness")
    for bname, mon in case.monitor.blocks if case.monitor is not None else ():
        body += [
            f"            if (!code && (!finite(st.{bname}, {mon.size}) || "
            f"!chol_pd(st.{bname}, {mon.n}, {_lit(ESCAPE_NORM)}, -1))) code = {esc};",
            f"            if (!code && !chol_pd(st.{bname}, {mon.n}, 0, 1)) code = {lost};",
        ]
    if domain is not None:
        body += [
            "            if (!code) {",
            f"                real mg[{dsize}];",
            "                const real tn = t + dt;",
            "                tt[0] = tn;",
        ]
        if ode:
            body.append(f"                (void){ref}_reference_rhs(xr, xrd);")
            if Role.REFERENCE_DDOT in roles:
                body.append(f"                (void){ref}_reference_ddot(xr, xrdd);")
        else:
            body.append(f"                (void){ref}_reference_0(tt, xr);")
            body.append(f"                (void){ref}_reference_1(tt, xrd);")
            if Role.REFERENCE_DDOT in roles or Role.REFERENCE_DDDOT in roles:
                body.append(f"                (void){ref}_reference_2(tt, xrdd);")
            if Role.REFERENCE_DDDOT in roles:
                body.append(f"                (void){ref}_reference_3(tt, xrddd);")
        if Role.PLANT_OUTPUT in roles:
            body.append("                plant_output(x, u_zero, d, pb, y);")
        body += [
            f"                {callf(domain, 'mg')}",
            f"                for (i = 0; i < {dsize}; ++i) if (!(mg[i] > 0)) code = "
            f"{STATUSES.index('left_domain')};",
            "            }",
        ]
    fin = [f"finite(x, {n})"] + ([f"finite(xr, {nr})"] if ode else [])
    fin += [f"finite(st.{bname}, {size})" for bname, _, size in blocks]
    body += [
        f"            if (!code && !({' && '.join(fin)})) code = "
        f"{STATUSES.index('integration_failed')};",
        "            if (code) {",
        "                status[b] = (signed char)code;",
        "                t_end[b] = t + dt;",
        "                break;",
        "            }",
        "        }",
        "    }",
        "    return 0;",
        "}",
        "",
    ]
    return "\n".join(ln for ln in lines + body if ln != "") + "\n"


@dataclass
class CDriver:
    """A compiled driver for one case, callable on a batch."""

    lib: ctypes.CDLL
    setup: ScenarioSetup
    case: ControllerCase
    compiler: str

    def run(self, x0: np.ndarray, p: np.ndarray | None) -> Sampled:
        """The batch (rows of ``x0``, plant parameters ``p`` per row or None)."""
        setup, case = self.setup, self.case
        batch, n, m = len(x0), setup.model.n_states, setup.model.n_inputs
        dt, steps, ks = sample_steps(setup)
        S, nr = len(ks), len(setup.xr0)
        X, U = np.full((S, batch, n), np.nan), np.full((S, batch, m), np.nan)
        XR = np.full((S, batch, nr), np.nan)
        gain = case.gain_function
        K = None
        if gain is not None:
            size = next(f for f in case.functions if f.name == gain).outputs[0].size
            K = np.full((S, batch, size), np.nan)
        status = np.zeros(batch, dtype=np.int8)
        t_end = np.zeros(batch)
        rec = np.ascontiguousarray(ks, dtype=np.intc)
        x0 = np.ascontiguousarray(x0, dtype=float)
        if p is None and setup.model.parameters:
            p = np.tile(setup.p, (batch, 1))
        pp = np.ascontiguousarray(p, dtype=float) if p is not None else None
        dbl = ctypes.POINTER(ctypes.c_double)

        def ptr(a):
            return a.ctypes.data_as(dbl) if a is not None else None

        self.lib.sweep_run(
            ctypes.c_int(batch),
            ctypes.c_int(steps),
            ctypes.c_double(dt),
            ctypes.c_int(S),
            rec.ctypes.data_as(ctypes.POINTER(ctypes.c_int)),
            ptr(x0),
            ptr(pp),
            ptr(X),
            ptr(XR),
            ptr(U),
            ptr(K),
            status.ctypes.data_as(ctypes.POINTER(ctypes.c_byte)),
            ptr(t_end),
        )
        return Sampled(ks * dt, X, XR, U, K, status, t_end)


def build_driver(setup: ScenarioSetup, case: ControllerCase, compiler: str) -> CDriver:
    """Render the plant's, reference's and controller's C with the build's templates, write
    the driver, compile them into one shared library with the strict flags and load it."""
    from modelgen.codegen.build import render_controller_module, render_functions, render_model
    from modelgen.codegen.compile import compile_shared
    from modelgen.codegen.standard import model_functions
    from modelgen.controllers.scenario import module_name

    model = setup.model
    plant_fns = model_functions(model, ("rhs", "output") if model.outputs else ("rhs",))
    ref = module_name(setup.scenario.name, "reference")
    with tempfile.TemporaryDirectory(prefix="modelgen-sweep-c-") as tmp:
        root = Path(tmp)
        files = {
            **render_model(model).files,
            **render_functions(
                ref, setup.reference.functions, f"the reference of scenario {setup.scenario.name}"
            ),
            **render_controller_module(
                case.module, case.controller, case.functions, case.recipe.origin
            ).files,
        }
        for rel, text in files.items():
            if rel.endswith((".c", ".h")) and not rel.endswith("main.c"):
                (root / Path(rel).name).write_text(text)
        (root / "sweep_driver.c").write_text(_source(setup, case, model.name, ref, plant_fns))
        sources = [root / f"{name}.c" for name in (model.name, ref, case.module)]
        lib_path = compile_shared(
            [root / "sweep_driver.c", *sources],
            root / "libsweep.so",
            compiler=compiler,
            include_dirs=[root],
            extra_flags=("-O2",),
        )
        lib = ctypes.CDLL(str(lib_path))
    lib.sweep_run.restype = ctypes.c_int
    return CDriver(lib, setup, case, compiler)
