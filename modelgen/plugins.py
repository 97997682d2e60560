"""What a plug-in file may register, for every layer's registry (importable from every layer)."""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["PLUGIN_REGISTRIES"]

#: One function per registry a plug-in may add to besides the case kinds (codegen's backends):
#: given the plug-in's module name, True when that module registered something there. The
#: plug-in loader (:func:`modelgen.controllers.registry.load_plugin`) refuses a file that
#: registered nothing anywhere.
PLUGIN_REGISTRIES: list[Callable[[str], bool]] = []
