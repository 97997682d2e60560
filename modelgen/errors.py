"""The one exception type for user mistakes, which the CLI turns into a single stderr line."""


class ModelgenError(Exception):
    """A user-facing error: bad input, unknown name, unphysical data, infeasible request.

    The CLI prints ``str(error)`` on one line of stderr and exits non-zero, without a traceback.
    """
