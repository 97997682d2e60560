"""Names in one place: the generated functions' names, and the model names that cannot be
built because they collide with what a build writes or what the generated code includes or
imports.

Generated functions. Every backend writes a module's functions under the names below (C:
``<module>_<name>``, numpy: ``<name>``, MATLAB: ``<module>_<name>``), and the verifier calls
them by these names; a name is spelled here and nowhere else. Backend names come from the
registry (:data:`modelgen.codegen.backends.BACKENDS`), not from this module.

Reserved model names. A model ``M`` becomes the folder ``M/`` holding ``M.h``, ``M.c``, ``M.py``
and ``main.c``; the documented ``-I M/`` puts ``M.h`` before the system headers, and a
``sys.path`` entry for ``M/`` puts ``M.py`` before the installed modules. So ``M`` may not be

- a name modelgen itself writes in the output folder (``main``: ``M/main.c`` would be both the
  model's source and the example; ``controllers``: the controllers' folder; ``manifest``,
  ``modelgen``);
- a C standard header (``math``, ``stdio``, ...: ``#include <math.h>`` would find ``M.h``);
- a Python standard-library module or a module the generated code imports (``numpy``).
"""

from __future__ import annotations

import sys

from modelgen.errors import ModelgenError

__all__ = [
    "RHS",
    "RHS_JAC_X",
    "RHS_JAC_U",
    "OUTPUT",
    "PREPARE",
    "REFERENCE_RHS",
    "REFERENCE_DDOT",
    "LOOP_RHS",
    "LOOP_OUTPUTS",
    "reference_function",
    "C_STANDARD_HEADERS",
    "OUTPUT_NAMES",
    "check_module_name",
    "reserved_reason",
]

#: A model's state derivative xdot = f(x) + G(x) u + E(x) d.
RHS = "rhs"
#: The Jacobians of :data:`RHS` with respect to the state x and the input u.
RHS_JAC_X = "rhs_jac_x"
RHS_JAC_U = "rhs_jac_u"
#: A model's measured output y = h(x).
OUTPUT = "output"
#: A model's parameter preparation (the prepared struct from the parameter vector p).
PREPARE = "prepare"
#: A reference ODE xr' = s(xr): s, and its second derivative J_s s.
REFERENCE_RHS = "reference_rhs"
REFERENCE_DDOT = "reference_ddot"
#: A closed loop's right-hand side zdot and its outputs (u, the reference, monitors, ...).
LOOP_RHS = "loop_rhs"
LOOP_OUTPUTS = "loop_outputs"


def reference_function(k: int) -> str:
    """The name of the function giving the k-th time derivative of a reference r(t)."""
    return f"reference_{k}"


#: Names of files and folders a build writes at the top of the output folder or per model.
OUTPUT_NAMES = frozenset({"main", "controllers", "manifest", "modelgen"})

#: The headers of C99 and C11 (``<M.h>``).
C_STANDARD_HEADERS = frozenset({
    "assert", "complex", "ctype", "errno", "fenv", "float", "inttypes", "iso646", "limits",
    "locale", "math", "setjmp", "signal", "stdalign", "stdarg", "stdatomic", "stdbool",
    "stddef", "stdint", "stdio", "stdlib", "stdnoreturn", "string", "tgmath", "threads",
    "time", "uchar", "wchar", "wctype",
})  # fmt: skip

#: Modules the generated Python imports besides the standard library.
_IMPORTED = frozenset({"numpy"})


def reserved_reason(name: str) -> str | None:
    """Why ``name`` cannot be a generated module's name, or None if it can."""
    if name.lower() in OUTPUT_NAMES:
        return "it is the name of a file or folder that modelgen build writes"
    if name in C_STANDARD_HEADERS:
        return f"{name}.h would shadow the C standard header <{name}.h>"
    if name in sys.stdlib_module_names or name in _IMPORTED:
        return f"{name}.py would shadow the Python module {name!r}"
    return None


def check_module_name(name: str, what: str = "model") -> None:
    """Refuse a reserved name with the reason and the advice to rename it."""
    reason = reserved_reason(name)
    if reason is not None:
        raise ModelgenError(f"{what} name {name!r} is reserved: {reason}; rename the {what}")
