"""CConfig: everything that shapes a module's C besides its functions."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from modelgen.codegen.integrators import DEFAULT_INTEGRATOR, tableau
from modelgen.codegen.targets import DEFAULT_TARGET, Target, get_target
from modelgen.errors import ModelgenError

__all__ = ["CConfig", "DEFAULT_CONFIG", "PRECISIONS", "PARAMETER_MODES"]

#: The C real types a module can use.
PRECISIONS = ("double", "float")
#: How a model's parameters reach its functions: a prepared struct filled once per parameter
#: set (``prm``), or folded into the code as constants (``modelgen build --bake-params``).
PARAMETER_MODES = ("prepared", "baked")


@dataclass(frozen=True)
class CConfig:
    """The C backend's configuration of one module; refused at construction when invalid.

    ``precision`` is the real type; ``target`` a :mod:`modelgen.codegen.targets` name (a
    cross target is stated in the header and bounds the RAM a staged step may take);
    ``status_check`` False generates functions without the singularity check (they always
    return 0), where ``MODELGEN_NO_STATUS_CHECK`` compiles it out; ``integrator`` is the
    fixed-step method of a controller's ``*_step`` (:mod:`modelgen.codegen.integrators`);
    ``parameters`` is ``"prepared"`` or ``"baked"`` (the model's parameters were substituted
    by :func:`modelgen.codegen.render.bake_parameters`, so it must have none left).
    ``combine_coefficients`` (``modelgen build --combine-coefficients``) sums the parameter-only
    coefficients of each monomial of a model's functions into one prepared entry
    (:func:`modelgen.codegen.prepared.prepare_functions` with ``collect``; the numpy module runs
    the same programs) and, in a float build, computes ``*_prepare`` in double, each entry
    rounded to float once when it is stored.
    ``fast_math`` (``modelgen build --fast-math BUDGET``) is the error budget of a float
    build's call sites (:mod:`modelgen.codegen.fastmath.budget`); ``fast_calls`` the sites
    chosen for the certified functions, ``(function name, call)`` pairs (the call as sympy
    prints it), which the model's renderer fills from the budget.
    """

    precision: str = "double"
    target: str = DEFAULT_TARGET
    status_check: bool = True
    integrator: str = DEFAULT_INTEGRATOR
    parameters: str = "prepared"
    combine_coefficients: bool = False
    fast_math: float | None = None
    fast_calls: tuple[tuple[str, str], ...] = ()

    def __post_init__(self) -> None:
        if self.precision not in PRECISIONS:
            raise ModelgenError(f"precision must be 'double' or 'float', got {self.precision!r}")
        get_target(self.target)  # a one-line error listing the known targets
        tableau(self.integrator)  # likewise for the integrators
        if self.parameters not in PARAMETER_MODES:
            raise ModelgenError(f"parameters must be one of {', '.join(PARAMETER_MODES)}, "
                                f"got {self.parameters!r}")  # fmt: skip
        if self.fast_math is not None and self.precision != "float":
            raise ModelgenError(
                "--fast-math needs a float build (--precision float, or a "
                "target whose real is float such as --target atmega2560)"
            )

    @property
    def platform(self) -> Target:
        """The :class:`~modelgen.codegen.targets.Target` named by ``target``."""
        return get_target(self.target)

    @property
    def wide_prepare(self) -> bool:
        """Whether ``*_prepare`` computes in double in a module whose real is float."""
        return self.combine_coefficients and self.precision == "float"

    @property
    def suffix(self) -> str:
        """The C literal suffix of the real type (``f`` for float)."""
        return "f" if self.precision == "float" else ""

    @property
    def real_bytes(self) -> int:
        """The size of the real type on the target (avr-gcc's double is 32-bit)."""
        return 4 if self.precision == "float" or self.platform.double_bits == 32 else 8

    def header_note(self) -> str:
        """What the header says about the target (empty for the host)."""
        return self.platform.header_note(self.precision)

    def key(self) -> dict:
        """The fields as plain data (for cache keys)."""
        return asdict(self)


#: The host, double, status check on, RK4, prepared parameters: ``modelgen build``'s default.
DEFAULT_CONFIG = CConfig()
