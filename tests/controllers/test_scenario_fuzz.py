"""Property-based fuzzing of the scenario reader (Hypothesis): the shipped scenarios with a
few edits each (tests/toml_mutations.py) are loaded in full; each is accepted, or rejected with
one ModelgenError line that names the file and, when the mistake is somewhere in it, the
line. Any other exception is a bug of the reader (two were: a list as a case's ``kind`` or
``like`` raised TypeError)."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest
from hypothesis import given

from modelgen.controllers.scenario import load_scenario, scenario_cases
from modelgen.errors import ModelgenError
from modelgen.resources import scenarios_dir
from tests.toml_mutations import check_rejection, fuzz_settings, mutated

SCENARIOS = {p.name: p.read_text() for p in sorted(scenarios_dir().glob("*.toml"))}


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def _read(load, folder: Path, name: str, data: bytes) -> None:
    # under its own name: a scenario's [scenario] name must be its file's stem
    path = folder / name
    path.write_bytes(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a shipped set's documented unphysical values warn
        try:
            load(str(path))
        except ModelgenError as err:
            check_rejection(str(err), path)


@fuzz_settings(5000)
@given(doc=mutated(SCENARIOS))
def test_a_scenario_is_loaded_or_rejected_in_one_line(folder, doc):
    _read(load_scenario, folder, *doc)


@fuzz_settings(1000)
@given(doc=mutated(SCENARIOS))
def test_a_scenario_s_cases_are_listed_or_rejected_in_one_line(folder, doc):
    """What a build reads of a scenario (its cases, without the model) keeps the rule too."""
    _read(scenario_cases, folder, *doc)


def test_a_rejection_names_the_line_of_the_key(folder):
    text = SCENARIOS["thesis-3.5.toml"]
    lines = text.splitlines()
    for old, new in (("horizon = 10.0", "horizn = 10.0"), ('kind = "pdc"', 'kind = ["pdc"]'),
                     ('like = "rde_as_printed"', 'like = ["rde_as_printed"]')):  # fmt: skip
        number = next(k for k, line in enumerate(lines, 1) if line.startswith(old))
        path = folder / "thesis-3.5.toml"
        path.write_text(text.replace(old, new, 1))
        with pytest.raises(ModelgenError) as err:
            load_scenario(str(path))
        assert str(err.value).startswith(f"thesis-3.5.toml:{number}: "), str(err.value)
