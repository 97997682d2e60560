"""Property-based fuzzing of the vehicle, spec and parameter-set readers (Hypothesis).

Each test reads thousands of near-valid documents (tests/toml_mutations.py: the shipped files
with a few edits each). A document is accepted, or rejected with a ModelgenError of one line
that names the file and, when the mistake is somewhere in it, the line; any other exception
is a bug of the reader. The scenario reader is fuzzed in tests/controllers/.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from modelgen.errors import ModelgenError
from modelgen.model.params import PARAMS_DIR, load_parameter_set
from modelgen.model.spec import load_spec_with_values
from modelgen.model.vehicle import is_vehicle_file, read_vehicle
from tests.toml_mutations import _toml_string, check_rejection, fuzz_settings, mutated

#: Pieces of units and of expressions, joined at random: pint's names and ours, powers, the
#: grammar's operators and functions, constants, and what is neither.
_UNIT_PIECES = ("kg", "m", "s", "N", "rad", "g", "cm", "deg", "knot", "lbf", "kgf", "degC",
                "flurg", "k", "^", "^2", "^-1", "**", "*", "/", " ", "1", "(", ")", "_",
                ".")  # fmt: skip
_VALUE_PIECES = ("1", "0", "2.5", "1e308", "+", "-", "*", "/", "**", "(", ")", "pi", "rho",
                 "a", "nope", "sqrt(", "log(", "exp(", "sin(", "atan2(", ",", " ",
                 "9999")  # fmt: skip

ROOT = Path(__file__).resolve().parents[2]
_EXAMPLES = sorted((ROOT / "examples").glob("*.toml"))
VEHICLES = {p.name: p.read_text() for p in _EXAMPLES if is_vehicle_file(p)}
SPECS = {p.name: p.read_text() for p in [*_EXAMPLES, *sorted((ROOT / "tests/model/data").glob(
    "*.toml"))] if not is_vehicle_file(p) and "[equations]" in p.read_text()}  # fmt: skip
PARAMETER_SETS = {p.name: p.read_text() for p in sorted(PARAMS_DIR.glob("*.toml"))}


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


def _read(load, path: Path, data: bytes):
    """``load(path)`` on ``data``: the result, or the checked one-line rejection."""
    path.write_bytes(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a documented unphysical set warns: not a rejection
        try:
            return load(path)
        except ModelgenError as err:
            check_rejection(str(err), path)
            return None


def test_the_documents_are_the_shipped_files():
    assert len(VEHICLES) >= 4 and "planar_vehicle.toml" in SPECS and len(PARAMETER_SETS) >= 2


@fuzz_settings(4000)
@given(doc=mutated(VEHICLES), allow=st.booleans())
def test_a_vehicle_file_is_read_or_rejected_in_one_line(folder, doc, allow):
    _read(lambda p: read_vehicle(p, allow), folder / "vehicle.toml", doc[1])


def _joined(pieces: tuple[str, ...]) -> st.SearchStrategy[str]:
    return st.lists(st.sampled_from(pieces), max_size=12).map("".join)


@fuzz_settings(600)
@given(unit=_joined(_UNIT_PIECES), value=_joined(_VALUE_PIECES), number=st.booleans())
def test_a_vehicle_unit_or_expression_is_read_or_rejected_in_one_line(folder, unit, value, number):
    """Any unit text and any expression of the file's constants, as a vehicle's mass."""
    value_text = "4.28" if number else _toml_string(value)
    text = (
        VEHICLES["thesis_auv.toml"]
        .replace(
            'm = { value = 4.28, unit = "kg" }',
            f"m = {{ value = {value_text}, unit = {_toml_string(unit)} }}",
        )
        .replace("[rigid_body]", '[constants]\nrho = 1026\na = "rho/2"\n\n[rigid_body]')
    )
    _read(read_vehicle, folder / "vehicle.toml", text.encode())


@fuzz_settings(4000)
@given(doc=mutated(SPECS))
def test_a_spec_file_is_read_or_rejected_in_one_line(folder, doc):
    _read(load_spec_with_values, folder / "spec.toml", doc[1])


@fuzz_settings(6000)
@given(doc=mutated(PARAMETER_SETS), allow=st.booleans())
def test_a_parameter_set_is_read_or_rejected_in_one_line(folder, doc, allow):
    _read(lambda p: load_parameter_set(str(p), allow), folder / "set.toml", doc[1])
