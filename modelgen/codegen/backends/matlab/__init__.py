"""The MATLAB/Octave backend: vectorised ``.m`` functions, their printer and Octave's loader."""

from modelgen.codegen.backends.matlab.backend import MATLAB_BACKEND, OCTAVE, OctaveEvaluator
from modelgen.codegen.backends.matlab.generate import MAX_NAME, generate_matlab, matlab_name
from modelgen.codegen.backends.matlab.printer import MATLAB_FUNCTIONS, MatlabPrinter, escape_matlab

__all__ = ["MATLAB_BACKEND", "OCTAVE", "OctaveEvaluator", "MAX_NAME", "generate_matlab",
           "matlab_name", "MATLAB_FUNCTIONS", "MatlabPrinter", "escape_matlab"]  # fmt: skip
