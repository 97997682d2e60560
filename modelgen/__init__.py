"""modelgen: derive AUV models from Fossen's equations and emit verified C and numpy code."""

import os

# SymPy memoises constructors and derivatives in an LRU cache of 1,000 entries by default; a
# cold build of the catalog reuses far more (the 6-DOF model's Jacobians, the controllers' CSE):
# 20,000 entries took about a tenth off it, with byte-identical output. SymPy reads the size
# when it is first imported, so this comes before any import of it; a size the user set wins.
os.environ.setdefault("SYMPY_CACHE_SIZE", "20000")

__version__ = "0.1.0"
