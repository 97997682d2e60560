"""What a `modelgen verify` run is asked to do: :class:`VerifyOptions` and the progress callback."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

__all__ = ["VerifyOptions", "Progress"]

#: A progress callback: one short line per step.
Progress = Callable[[str], None]


@dataclass
class VerifyOptions:
    """What to verify and where to write the report."""

    scenarios: tuple[str, ...] | None = None  # None: every shipped scenario
    generated_dir: Path | None = None  # None: the repository's generated/
    report_dir: Path | None = None
    compilers: tuple[str, ...] | None = None  # None: DEFAULT_COMPILERS, those found
    float_builds: bool = True
    skip_equivalence: bool = False
    skip_scenarios: bool = False
    robustness: bool = True  # run the scenarios' robustness claims (small campaigns)
    #: Models (from spec or vehicle files) that are the symbolic references of the generated
    #: modules of their names, which are not in the catalog.
    references: tuple = ()
    #: The ``--model`` arguments those references were loaded from (a named model that the
    #: generated folder does not hold is built from its one into the work folder).
    model_specs: tuple[str, ...] = ()
    #: Check the named models alone (``--model`` without ``--all``): no other generated
    #: model, no controllers.
    named_only: bool = False
    #: Worker processes: the equivalence phase and each scenario are independent jobs.
    jobs: int = 1
    #: Plug-in files registering case kinds (loaded again in every worker process).
    plugins: tuple[str, ...] = ()
