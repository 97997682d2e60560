"""The numpy backend's registry entry (:class:`NumpyBackend`): one Python module per module."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from modelgen.codegen.backends import BackendConfig, CallEach, Evaluator, ModuleRequest
from modelgen.codegen.backends.numpy.generate import generate_numpy, load_numpy_module
from modelgen.codegen.backends.numpy.printer import NumpyPrinter
from modelgen.codegen.printers import NUMPY_FUNCTIONS
from modelgen.codegen.templating import escape_python

__all__ = ["NumpyBackend", "NUMPY_BACKEND"]


class NumpyBackend:
    """numpy: ``<module>.py``, vectorised over leading batch axes, imported in-process."""

    name = "numpy"
    title = "a numpy module, vectorised over leading batch axes"
    config_class = BackendConfig
    printer = NumpyPrinter
    functions = NUMPY_FUNCTIONS
    template_folder = "numpy"
    language = "python"
    suffixes = (".py",)
    escaper = staticmethod(escape_python)
    generation_tool = None
    tool = None
    loop = True

    def generate(self, request: ModuleRequest) -> dict[str, str]:
        """The module (a controller's ``init`` and ``step`` with it)."""
        r = request
        return generate_numpy(r.name, r.programs, origin=r.origin, input_hash=r.input_hash,
                              templates=r.templates, stateful=r.stateful,
                              prepared=r.prepared, parameters=r.parameters)  # fmt: skip

    def files(self, module: str, functions: Sequence[str]) -> tuple[str, ...]:
        """``<module>.py``."""
        return (f"{module}.py",)

    def load(self, source_dir: Path, module: str, functions: Sequence, workdir: Path, *,
             precision: str, compilers: Sequence[str]) -> dict[str, Evaluator | str]:  # fmt: skip
        """The module imported from its file (an import failure is the label's reason)."""
        try:
            mod = load_numpy_module(Path(source_dir) / f"{module}.py")
        except Exception as err:  # noqa: BLE001 - any import error is a verification failure
            return {self.name: f"import failed: {type(err).__name__}: {err}"}

        def call(fn: str, args) -> tuple[int, tuple]:
            with np.errstate(all="ignore"):
                got = getattr(mod, fn)(*args)
            return 0, got if isinstance(got, tuple) else (got,)

        return {self.name: CallEach(call)}


NUMPY_BACKEND = NumpyBackend()
