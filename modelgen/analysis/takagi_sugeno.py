"""Compatibility module: the T-S code lives in :mod:`modelgen.analysis.fuzzy`; import from there.

Every public name this module had is re-exported unchanged (with the package's new ones), and so
are the private box helpers ``_check_region``, ``_box_extrema`` and ``_vanishes_on_box``.
"""

from modelgen.analysis.fuzzy import *  # noqa: F403
from modelgen.analysis.fuzzy import __all__ as _fuzzy_all
from modelgen.analysis.fuzzy.box import box_extrema as _box_extrema  # noqa: F401
from modelgen.analysis.fuzzy.box import check_region as _check_region  # noqa: F401
from modelgen.analysis.fuzzy.sector import _vanishes_on_box  # noqa: F401

__all__ = list(_fuzzy_all)
