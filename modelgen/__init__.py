"""modelgen: derive AUV models from Fossen's equations and emit verified C and numpy code."""

__version__ = "0.1.0"
