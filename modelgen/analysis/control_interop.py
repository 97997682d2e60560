"""python-control interoperation: local models as ``control.StateSpace`` and as Python source.

python-control is an optional extra (``pip install modelgen[control]``); without it these
functions end in one ModelgenError line naming the extra.
"""

from __future__ import annotations

from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

from modelgen.errors import ModelgenError

if TYPE_CHECKING:
    from modelgen.analysis.linearize import LocalModel

#: what the user types to get python-control
EXTRA_HINT = "pip install 'modelgen[control]'"


def require_control() -> ModuleType:
    """The ``control`` module, or a one-line ModelgenError naming the extra to install."""
    try:
        import control
    except ImportError:
        raise ModelgenError(f"python-control is not installed: {EXTRA_HINT}") from None
    return control


def statespace_parts(local: LocalModel, disturbances: bool = False) -> dict[str, Any]:
    """A, B, C, D and the signal names of ``control.ss`` for a numeric local model.

    The inputs are the model's inputs, then (with ``disturbances``) its disturbances; D = 0
    because y = h(x) does not depend on the inputs.
    """
    num = local.numeric()
    inputs = list(local.inputs)
    B = num["B"]
    if disturbances:
        inputs += list(local.disturbances)
        B = np.hstack([B, num["E"]])
    C = num["C"]
    return {
        "A": num["A"],
        "B": B,
        "C": C,
        "D": np.zeros((C.shape[0], B.shape[1])),
        "states": list(local.states),
        "inputs": inputs,
        "outputs": list(local.outputs),
        "name": local.name,
    }


def statespace(local: LocalModel, disturbances: bool = False):
    """``control.StateSpace`` of a numeric local model, with its state, input, output names."""
    control = require_control()
    parts = statespace_parts(local, disturbances)
    return control.ss(parts.pop("A"), parts.pop("B"), parts.pop("C"), parts.pop("D"), **parts)


def _array(values: np.ndarray) -> str:
    if not values.size:
        return f"np.zeros({values.shape})"
    # repr of a float round-trips exactly, so the printed system is the linearisation itself
    rows = ",\n".join("    [" + ", ".join(repr(float(v)) for v in row) + "]" for row in values)
    return f"np.array([\n{rows}\n])"


def statespace_source(local: LocalModel, comment: str, disturbances: bool = False) -> str:
    """Python that builds the local model's ``control.StateSpace`` (``sys``), exact floats."""
    statespace(local, disturbances)  # python-control present and accepting the names
    parts = statespace_parts(local, disturbances)
    left_out = "the affine offset" + ("" if disturbances else " and the disturbance input E")
    lines = [f"# {comment}", f"# x' = A x + B u, y = C x ({left_out} left out)",
             "import control", "import numpy as np", ""]  # fmt: skip
    for key in ("A", "B", "C", "D"):
        lines.append(f"{key} = {_array(parts[key])}")
    lines.append("sys = control.ss(")
    lines.append("    A, B, C, D,")
    for key in ("states", "inputs", "outputs", "name"):
        lines.append(f"    {key}={parts[key]!r},")
    lines.append(")")
    return "\n".join(lines)
