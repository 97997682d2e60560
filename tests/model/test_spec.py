"""User model specs (TOML): a planar vessel loads with the right equations, and bad or hostile
specs are rejected with file, line and offending text, without executing anything they name."""

from __future__ import annotations

import builtins
import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import sympy as sp

from modelgen.errors import ModelgenError
from modelgen.model import spec as spec_module
from modelgen.model.catalog import load_model
from modelgen.model.spec import (
    FUNCTIONS,
    is_model_spec,
    load_spec,
    load_spec_with_values,
    parse_expression,
    spec_parameter_set,
    spec_parameter_values,
)

DATA = Path(__file__).parent / "data"
REPO = Path(__file__).resolve().parents[2]  # the checkout these tests live in
EXAMPLE = REPO / "examples" / "planar_vehicle.toml"
DOCS = REPO / "docs" / "spec.md"

# A 3-DOF planar surface vessel, written the way a user would (kinematics spelt out
# differently from examples/planar_vehicle.toml, so the two are independent inputs).
PLANAR = """\
name = "planar_vessel"
description = "3-DOF planar surface vessel"
states = [
    { name = "x", unit = "m" }, { name = "y", unit = "m" }, { name = "psi", unit = "rad" },
    { name = "u", unit = "m/s" }, { name = "v", unit = "m/s" }, { name = "r", unit = "rad/s" },
]
inputs = [{ name = "tau_u", unit = "N" }, { name = "tau_r", unit = "N m" }]
disturbances = ["d_u", "d_v", "d_r"]

[parameters]
m = { value = 23.8, unit = "kg" }
Iz = { value = 1.76, unit = "kg m^2" }
X_udot = { value = -2.0, unit = "kg" }
Y_vdot = { value = -10.0, unit = "kg" }
N_rdot = { value = -1.0, unit = "kg m^2" }
X_u = { value = -0.72, unit = "kg/s" }
X_uu = { value = -1.33, unit = "kg/m" }
Y_v = -0.86
N_r = { value = -0.5 }

[equations]
x = "cos(psi)*u - sin(psi)*v"
y = "sin(psi)*u + cos(psi)*v"
psi = "r"
u = "(tau_u + d_u + (m - Y_vdot)*v*r + X_u*u + X_uu*abs(u)*u) / (m - X_udot)"
v = "(d_v - (m - X_udot)*u*r + Y_v*v) / (m - Y_vdot)"
r = "(tau_r + d_r + (Y_vdot - X_udot)*u*v + N_r*r) / (Iz - N_rdot)"

[outputs]
y_pos_x = "x"
y_pos_y = "y"
y_heading = "psi"
"""


def write(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def planar_expected() -> dict[str, object]:
    """The planar vessel built directly with SymPy (real symbols), independent of the loader."""
    R = {n: sp.Symbol(n, real=True) for n in "x y psi u v r tau_u tau_r d_u d_v d_r".split()}
    P = {n: sp.Symbol(n, real=True) for n in "m Iz X_udot Y_vdot N_rdot X_u X_uu Y_v N_r".split()}
    x, y, psi, u, v, r = (R[n] for n in "x y psi u v r".split())
    m11, m22, m33 = P["m"] - P["X_udot"], P["m"] - P["Y_vdot"], P["Iz"] - P["N_rdot"]
    # Fossen's planar model: eta_dot = R(psi) nu, M nu_dot = tau + tau_E - C(nu) nu - D(nu) nu
    Rot = sp.Matrix([[sp.cos(psi), -sp.sin(psi), 0], [sp.sin(psi), sp.cos(psi), 0], [0, 0, 1]])
    nu = sp.Matrix([u, v, r])
    M = sp.diag(m11, m22, m33)
    C = sp.Matrix([[0, 0, -m22 * v], [0, 0, m11 * u], [m22 * v, -m11 * u, 0]])
    D = -sp.diag(P["X_u"] + P["X_uu"] * sp.Abs(u), P["Y_v"], P["N_r"])
    tau = sp.Matrix([R["tau_u"], 0, R["tau_r"]])
    tau_E = sp.Matrix([R["d_u"], R["d_v"], R["d_r"]])
    rhs = sp.Matrix.vstack(Rot * nu, M.inv() * (tau + tau_E - C * nu - D * nu))
    G = sp.zeros(6, 2)
    G[3, 0], G[5, 1] = 1 / m11, 1 / m33
    E = sp.zeros(6, 3)
    E[3, 0], E[4, 1], E[5, 2] = 1 / m11, 1 / m22, 1 / m33
    return {"rhs": rhs, "G": G, "E": E, "h": sp.Matrix([x, y, psi]), "symbols": {**R, **P}}


def assert_same(actual, expected) -> None:
    diff = sp.simplify(sp.Matrix(actual) - sp.Matrix(expected))
    assert diff == sp.zeros(*diff.shape), diff


# -- a valid spec ------------------------------------------------------------------------------
class TestPlanarVessel:
    def test_loads_with_declared_orderings(self, tmp_path):
        model = load_spec(write(tmp_path, PLANAR))
        assert model.name == "planar_vessel"
        assert model.description == "3-DOF planar surface vessel"
        assert [s.name for s in model.states] == ["x", "y", "psi", "u", "v", "r"]
        assert [s.name for s in model.inputs] == ["tau_u", "tau_r"]
        assert [s.name for s in model.disturbances] == ["d_u", "d_v", "d_r"]
        assert [s.name for s in model.parameters] == [
            "m", "Iz", "X_udot", "Y_vdot", "N_rdot", "X_u", "X_uu", "Y_v", "N_r",
        ]  # fmt: skip
        assert model.outputs == ("y_pos_x", "y_pos_y", "y_heading")

    def test_rhs_and_affine_split_match_an_independent_construction(self, tmp_path):
        model = load_spec(write(tmp_path, PLANAR))
        want = planar_expected()
        assert_same(model.rhs, want["rhs"])
        assert_same(model.G, want["G"])
        assert_same(model.E, want["E"])
        assert_same(model.h, want["h"])
        # f is the drift: rhs at zero inputs and disturbances
        zero = {s: 0 for s in (*model.inputs, *model.disturbances)}
        assert_same(model.f, sp.Matrix(want["rhs"]).subs(zero))

    def test_symbols_are_the_real_symbols_of_the_rest_of_modelgen(self, tmp_path):
        model = load_spec(write(tmp_path, PLANAR))
        want = planar_expected()["symbols"]
        for s in (*model.states, *model.inputs, *model.disturbances, *model.parameters):
            assert s == want[s.name] and s.is_real
        # the same symbol objects, so x in the model *is* x of the independent construction
        assert model.rhs.free_symbols <= set(want.values())

    def test_parameter_values_and_units_are_the_default_set(self, tmp_path):
        path = write(tmp_path, PLANAR)
        model, values, units = load_spec_with_values(path)
        assert list(values) == [s.name for s in model.parameters]
        assert values["m"] == 23.8 and values["Y_v"] == -0.86 and values["N_r"] == -0.5
        assert all(isinstance(v, float) for v in values.values())
        assert units["m"] == "kg" and units["X_uu"] == "kg/m"
        assert units["Y_v"] == "" and units["N_r"] == ""  # given without a unit
        assert model.unit_map["psi"] == "rad" and model.unit_map["tau_r"] == "N m"
        assert "d_u" not in model.unit_map
        assert spec_parameter_values(path) == values
        assert spec_parameter_values(str(path)) == values  # the CLI passes a string
        assert model.default_parameter_set == str(path)

    def test_parameter_set_view_orders_values_like_the_parameter_vector(self, tmp_path):
        path = write(tmp_path, PLANAR)
        model, values, units = load_spec_with_values(path)
        pset = spec_parameter_set(path)
        assert pset.name == "planar_vessel" and pset.path == path
        assert pset.values == values and pset.units == units
        assert pset.vector_for(model) == list(values.values())

    def test_a_spec_is_told_apart_from_a_parameter_set_file(self, tmp_path):
        assert is_model_spec(write(tmp_path, PLANAR))
        assert not is_model_spec(write(tmp_path, "[parameters]\nm = 1.0\n", "set.toml"))
        assert not is_model_spec(write(tmp_path, "states = [", "broken.toml"))
        assert not is_model_spec(tmp_path / "missing.toml")

    def test_catalog_load_model_routes_toml_paths_here(self, tmp_path):
        path = write(tmp_path, PLANAR)
        assert load_model(path) == load_spec(path)
        assert load_model(str(path)).content_hash == load_spec(path).content_hash

    def test_the_shipped_example_is_the_same_vessel(self):
        model, values, _ = load_spec_with_values(EXAMPLE)
        assert model.name == "planar_vehicle"
        want = planar_expected()
        assert_same(model.rhs, want["rhs"])
        assert_same(model.h, want["h"])
        assert values["m"] - values["X_udot"] > 0 and values["Iz"] - values["N_rdot"] > 0


def test_the_documented_example_is_the_shipped_example(tmp_path):
    doc = DOCS.read_text()
    block = re.search(r"```toml\n(.*?)```", doc, re.S)
    assert block, "docs/spec.md has no toml example"
    documented = load_spec_with_values(write(tmp_path, block.group(1), "doc.toml"))
    shipped = load_spec_with_values(EXAMPLE)
    assert documented[0].content_hash == shipped[0].content_hash
    assert documented[0].units == shipped[0].units
    assert documented[1:] == shipped[1:]


class TestGrammar:
    names = {n: sp.Symbol(n, real=True) for n in ("x", "u", "a", "b")}

    @pytest.mark.parametrize(
        "text",
        [
            "a/b/x*u - x/2/3 + 4 - a*b/(x-u)**2**3",
            "-x**2",
            "2**-1**2",
            "a - b - x + u*a/b*x",
            "+x - -u",
            "(a + b)*(x - u)/(a*b)",
        ],
    )
    def test_operators_follow_python_precedence(self, text):
        # SymPy's own parser is used here only as an oracle on trusted, test-written strings.
        assert parse_expression(text, self.names) == sp.sympify(text, locals=self.names)

    @pytest.mark.parametrize("fname", sorted(FUNCTIONS))
    def test_every_listed_function_maps_to_sympy(self, fname):
        fn, arity = FUNCTIONS[fname]
        args = ["x", "u"][:arity]
        got = parse_expression(f"{fname}({', '.join(args)})", self.names)
        assert got == fn(*(self.names[a] for a in args))

    def test_the_functions_are_the_documented_list(self):
        documented = DOCS.read_text()
        for fname in FUNCTIONS:
            assert f"`{fname}" in documented, fname

    def test_decimal_literals_are_exact_and_pi_is_a_constant(self):
        assert parse_expression("0.1*x", self.names) == sp.Rational(1, 10) * self.names["x"]
        assert parse_expression("2.5e-3", self.names) == sp.Rational(1, 400)
        assert parse_expression("pi/2", self.names) == sp.pi / 2

    def test_expressions_may_span_lines_in_a_multiline_string(self, tmp_path):
        path = write(
            tmp_path,
            '''\
            name = "wrapped"
            states = ["z"]
            [equations]
            z = """
                -z
                + 1
            """
            ''',
        )
        z = sp.Symbol("z", real=True)
        assert load_spec(path).rhs[0] == 1 - z

    def test_a_long_sum_is_parsed(self):
        x, u = self.names["x"], self.names["u"]
        # 3000 terms: deeper than Python's default recursion limit lets ast.parse go
        text = " + ".join(f"x*u/{1 + i % 3} - u" for i in range(3000))
        want = (1000 + sp.Rational(1000, 2) + sp.Rational(1000, 3)) * x * u - 3000 * u
        assert parse_expression(text, self.names) == want


def test_optional_sections_default_to_no_inputs_and_full_state_output():
    model, values, units = load_spec_with_values(DATA / "minimal.toml")
    z = sp.Symbol("z", real=True)
    assert model.inputs == () and model.disturbances == () and model.parameters == ()
    assert model.G.shape == (1, 0) and model.E.shape == (1, 0)
    assert model.rhs == sp.ImmutableMatrix([-z / 2])
    assert model.outputs == ("y_z",) and model.h == sp.ImmutableMatrix([z])
    assert values == {} and units == {}


# -- bad specs ------------------------------------------------------------------------------------
BASE = """\
name = "toy"
states = ["x", "v"]
inputs = ["F"]
disturbances = ["w"]

[parameters]
k = { value = 2.0, unit = "N/m" }

[equations]
x = "v"
v = "-k*x + F + w"
"""


def replace_line(text: str, prefix: str, new: str) -> tuple[str, int]:
    """``text`` with its one line starting with ``prefix`` replaced by ``new`` (maybe several
    lines), and the 1-based number of the last line of ``new``."""
    lines = text.splitlines()
    hits = [i for i, line in enumerate(lines) if line.startswith(prefix)]
    assert len(hits) == 1, prefix
    lines[hits[0] : hits[0] + 1] = new.splitlines()
    return "\n".join(lines) + "\n", hits[0] + len(new.splitlines())


def line_of(text: str, prefix: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), 1) if line.startswith(prefix))


def assert_rejected(path: Path, *fragments: str, line: int | None = None) -> str:
    with pytest.raises(ModelgenError) as info:
        load_spec(path)
    message = str(info.value)
    assert str(path) in message
    if line is not None:
        assert message.startswith(f"{path}:{line}:"), message
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    assert "\n" not in message
    return message


def test_the_base_spec_is_valid(tmp_path):
    assert load_spec(write(tmp_path, BASE)).n_states == 2


@pytest.mark.parametrize(
    ("prefix", "new", "fragments"),
    [
        ('v = "', 'v = "-k*x + F + w + c"', ["[equations] v", "undeclared name 'c'"]),
        ('v = "', 'v = "-kk*x"', ["undeclared name 'kk'", "did you mean 'k'"]),
        ('v = "', 'v = "F**2"', ["state 'v' is not affine in the inputs", "F"]),
        ('v = "', 'v = "sin(w)"', ["state 'v' is not affine in the disturbances"]),
        ('v = "', 'v = "abs(F)"', ["not affine"]),
        ('v = "', 'v = "F*w"', ["not affine"]),
        ('v = "', 'v = 3', ["[equations] v", "must be a string, got an integer"]),
        ('v = "', 'v = ""', ["empty expression"]),
        ('v = "', 'v = "x +"', ["syntax error in expression"]),
        ('v = "', 'v = "x ^ 2"', ["use ** for powers"]),
        ('v = "', 'v = "1/(x - x)"', ["undefined"]),
        ('v = "', 'v = "sqrt(-1)*x"', ["not real"]),
        ('v = "', 'v = "acos(2)*x"', ["not real"]),
        ('v = "', 'v = "(-8)**(1/3)"', ["not real"]),
        ('v = "', 'v = "9**9**9"', ["number too large"]),
        ('v = "', 'v = "x**5000"', ["exponent too large"]),
        ('v = "', 'v = "x # comment"', ["comments"]),
        ('v = "', 'v = "sin(x, v)"', ["sin takes 1 argument, got 2"]),
        ('v = "', 'v = "sin"', ["function 'sin' must be called"]),
        ('v = "', 'w = "x"', ["[equations] w", "not a state"]),
        ('k = {', 'k = { value = "2", unit = "N/m" }', ["[parameters] k", "must be a number"]),
        ('k = {', 'k = { value = true }', ["must be a number, got a boolean"]),
        ('k = {', 'k = { value = nan }', ["must be finite"]),
        ('k = {', 'k = { unit = "N/m" }', ["needs a value"]),
        ('k = {', 'k = { value = 1, units = "N/m" }', ["unknown key"]),
        ('k = {', 'x = 1.0', ["[parameters] x", "declared twice (as a state and a parameter)"]),
        ('k = {', 'sin = 1.0', ["'sin' is the name of a built-in function"]),
        ('k = {', 'pi = 3.0', ["'pi' is the name of a built-in function or constant"]),
        ('k = {', '__k__ = 1.0', ["'__k__' is not a valid name"]),
        ('states =', 'states = ["x", "v", "x"]', ["states", "'x' is declared twice"]),
        ('states =', 'states = "x"', ["states", "must be a list of names, got a string"]),
        ('states =', 'states = ["x", 3]', ["entry 2 must be a name"]),
        ('states =', 'states = ["x", "v", "int"]', ["reserved word"]),
        ('states =', 'states = ["x", "v", "lambda"]', ["reserved word"]),
        ('states =', 'states = ["x", "v", "a b"]', ["not a valid name"]),
        ('states =', 'states = []', ["at least one state"]),
        ('inputs =', 'inputs = ["F", "sqrt"]', ["built-in function"]),
        ('name =', 'name = 7', ["name", "must be a string, got an integer"]),
        ('name =', 'name = "auv_body_3dof"', ["catalog model"]),
        ('name =', 'name = "../escape"', ["model name"]),
        ('name =', 'name = "toy"\nsolver = "rk4"', ["solver", "unknown top-level key"]),
    ],
)
def test_mistakes_are_reported_with_file_line_and_item(tmp_path, prefix, new, fragments):
    text, line = replace_line(BASE, prefix, new)
    assert_rejected(write(tmp_path, text), *fragments, line=line)


def test_affinity_is_judged_after_simplification(tmp_path):
    text = BASE.replace('v = "-k*x + F + w"', 'v = "F*sin(F)**2 + F*cos(F)**2 + w"')
    model = load_spec(write(tmp_path, text))
    assert model.G == sp.ImmutableMatrix([[0], [1]])
    assert model.f == sp.ImmutableMatrix([sp.Symbol("v", real=True), 0])


def test_a_state_without_an_equation_names_the_state(tmp_path):
    text = BASE.replace('v = "-k*x + F + w"\n', "")
    path = write(tmp_path, text)
    assert_rejected(path, "state 'v' has no equation", line=line_of(text, "[equations]"))


def test_outputs_may_not_use_inputs(tmp_path):
    text = BASE + '\n[outputs]\ny_x = "x"\ny_bad = "x + F"\n'
    path = write(tmp_path, text)
    assert_rejected(path, "[outputs] y_bad", "not on F", line=line_of(text, "y_bad"))


def test_output_name_may_not_clash_with_a_symbol(tmp_path):
    path = write(tmp_path, BASE + '\n[outputs]\nk = "x"\n')
    assert_rejected(path, "output name 'k' is already a parameter")


def test_missing_required_key_and_missing_file(tmp_path):
    path = write(tmp_path, BASE.replace('name = "toy"\n', ""))
    assert_rejected(path, "missing required key 'name'")
    with pytest.raises(ModelgenError, match="does not exist"):
        load_spec(tmp_path / "nope.toml")


def test_toml_syntax_error_gives_line_and_column(tmp_path):
    text = BASE.replace('x = "v"', 'x = "v')
    path = write(tmp_path, text)
    message = assert_rejected(path, "invalid TOML")
    assert re.search(rf"line {line_of(text, 'x = ')}, column \d+", message), message


@pytest.mark.parametrize("suffix", ["", "#some_model"])
def test_a_syntax_error_is_reported_as_one_with_its_line_whatever_the_model_suffix(
    tmp_path, suffix
):
    """FILE#MODEL used to say "a spec file defines one model" when FILE did not parse."""
    text = BASE.replace('x = "v"', 'x = "v')
    path = write(tmp_path, text)
    with pytest.raises(ModelgenError) as err:
        load_model(f"{path}{suffix}")
    line = line_of(text, "x = ")
    assert str(err.value).startswith(f"{path}:{line}: invalid TOML (syntax error at line {line}")
    assert "defines one model" not in str(err.value)


def test_non_utf8_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_bytes(b'name = "\xff"\n')
    assert_rejected(path, "not UTF-8")


def test_error_line_points_at_quoted_and_dotted_keys(tmp_path):
    text = BASE.replace('[equations]\nx = "v"\n', '[equations]\n"x" = "v.real"\n')
    path = write(tmp_path, text)
    assert_rejected(path, "attribute access", "'v.real'", line=line_of(text, '"x" ='))
    # the same table written with dotted keys at the top of the file
    body = BASE.replace('[equations]\nx = "v"\nv = "-k*x + F + w"\n', "")
    text = 'equations.x = "v"\nequations . v = "open(x)"\n' + body
    path = write(tmp_path, text, "dotted.toml")
    assert_rejected(path, "[equations] v", "unknown function 'open'", line=2)


def test_error_line_is_not_fooled_by_strings_comments_and_multiline_arrays(tmp_path):
    text = textwrap.dedent('''\
        name = "toy"
        description = """\\
        [equations] \\
        v = "a decoy line inside a string" \\
        """
        states = [
            "x",  # a comment with a [ bracket and v = "decoy"
            "v",
        ]
        inputs = ["F"]  # ]
        disturbances = ['w']
        [parameters]
        k = { value = 2.0, unit = "N/m [SI]" }
        [equations]
        x = "v"
        v = "-k*x + F + w + bad"
        ''')
    path = write(tmp_path, text)
    assert_rejected(path, "[equations] v", "undeclared name 'bad'", line=16)


# -- hostile specs ------------------------------------------------------------------------------
SENTINEL = "PWNED"
PAYLOADS = [
    f"__import__('os').system('touch {SENTINEL}')",
    f"__import__('os').environ.__setitem__('MODELGEN_{SENTINEL}', '1')",
    "().__class__.__bases__[0].__subclasses__()",
    "().__class__",
    f"open('{SENTINEL}', 'w')",
    f"exec(\"open('{SENTINEL}', 'w')\")",
    "eval('1')",
    "compile('1', 'f', 'eval')",
    "globals()",
    "lambda: 0",
    "(lambda: 0)()",
    "[x for x in v]",
    "{x: 1 for x in v}",
    "'str'",
    "x.real",
    "exp(x, y=1)",
    "sin(*[x])",
    "x[0]",
    "x if v else 0",
    "x and v",
    "x < v",
    "(y := x)",
    f"f'{{__import__(\"os\").system(\"touch {SENTINEL}\")}}'",
    "__builtins__",
    "sin.__call__(x)",
    "getattr(x, 'real')",
    "True",
    "None",
    "1j*x",
    "x @ v",
]


def hostile_spec(tmp_path: Path, payload: str, where: str) -> tuple[Path, int]:
    """BASE with ``payload`` as the equation of v or as an output expression."""
    quoted = "'''" + payload + "'''" if '"' in payload else '"' + payload + '"'
    if where == "equation":
        text = BASE.replace('v = "-k*x + F + w"', f"v = {quoted}")
        key = "v = "
    else:
        text = BASE + f"\n[outputs]\ny_bad = {quoted}\n"
        key = "y_bad = "
    return write(tmp_path, text), line_of(text, key)


@pytest.fixture
def nothing_may_execute(monkeypatch, tmp_path):
    """Make every door to code execution raise, and run in an empty directory."""
    import sympy.parsing.sympy_parser as sympy_parser

    class Executed(BaseException):  # not an Exception: nothing may swallow it
        pass

    def forbid(name):
        def trap(*args, **kwargs):
            raise Executed(name)

        return trap

    real_compile = builtins.compile

    def ast_only_compile(source, filename, mode, flags=0, *args, **kwargs):
        import ast

        if not flags & ast.PyCF_ONLY_AST:
            raise Executed("compile")
        return real_compile(source, filename, mode, flags, *args, **kwargs)

    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv(f"MODELGEN_{SENTINEL}", raising=False)
    monkeypatch.setattr(builtins, "eval", forbid("eval"))
    monkeypatch.setattr(builtins, "exec", forbid("exec"))
    monkeypatch.setattr(builtins, "compile", ast_only_compile)
    monkeypatch.setattr(os, "system", forbid("os.system"))
    monkeypatch.setattr(subprocess, "Popen", forbid("subprocess.Popen"))
    monkeypatch.setattr(sympy_parser, "parse_expr", forbid("sympy parse_expr"))
    monkeypatch.setattr(sympy_parser, "eval_expr", forbid("sympy eval_expr"))
    yield tmp_path
    assert not (tmp_path / SENTINEL).exists()
    assert f"MODELGEN_{SENTINEL}" not in os.environ


@pytest.mark.parametrize("where", ["equation", "output"])
@pytest.mark.parametrize("payload", PAYLOADS)
def test_hostile_expressions_are_rejected_and_never_run(nothing_may_execute, payload, where):
    path, line = hostile_spec(nothing_may_execute, payload, where)
    message = assert_rejected(path, line=line)
    key = "[equations] v" if where == "equation" else "[outputs] y_bad"
    assert key in message
    # the message quotes the offending part of the expression
    quoted = re.search(r": '(.*)'$|: \"(.*)\"$", message)
    assert quoted, message
    fragment = quoted.group(1) or quoted.group(2)
    assert fragment.replace("\\'", "'") in payload or "syntax error" in message, message


def test_a_valid_spec_loads_with_every_execution_door_shut(nothing_may_execute):
    model = load_spec(write(nothing_may_execute, PLANAR))
    assert model.n_states == 6


def test_the_loader_source_never_calls_eval_or_sympify():
    source = Path(spec_module.__file__).read_text()
    code = "\n".join(line.split("#")[0] for line in source.splitlines())
    for forbidden in ("eval(", "exec(", "sympify(", "parse_expr(", "S(", "lambdify("):
        assert forbidden not in code.replace('mode="eval"', ""), forbidden


# -- through the CLI ---------------------------------------------------------------------------
def _cli():
    from modelgen.cli import main

    if "show" not in main.commands:
        pytest.skip("`modelgen show` is not registered yet (modelgen/cli/model_commands.py)")
    return main


def run_cli(*args: str):
    from click.testing import CliRunner

    return CliRunner().invoke(_cli(), list(args))


@pytest.mark.parametrize("form", ["--spec", "positional"])
def test_show_json_of_a_spec(tmp_path, form):
    path = write(tmp_path, PLANAR)
    args = ["show", "--spec", str(path), "--json"] if form == "--spec" else ["show", str(path)]
    if form == "positional":
        args.append("--json")
    result = run_cli(*args)
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["name"] == "planar_vessel"
    assert data["states"] == ["x", "y", "psi", "u", "v", "r"]
    assert data["inputs"] == ["tau_u", "tau_r"]
    assert data["disturbances"] == ["d_u", "d_v", "d_r"]
    assert data["outputs"] == ["y_pos_x", "y_pos_y", "y_heading"]
    _, values, _ = load_spec_with_values(path)
    assert list(data["parameters"].items()) == list(values.items())
    want = planar_expected()
    symbols = want["symbols"]
    # the printed strings are SymPy syntax: read them back (trusted output) and compare
    rhs = [sp.sympify(s, locals=symbols) for s in data["rhs"]]
    assert_same(rhs, want["rhs"])
    h = [sp.sympify(s, locals=symbols) for s in data["output_map"]]
    assert_same(h, want["h"])


def test_show_rejects_a_hostile_spec_with_one_line_and_no_traceback(tmp_path):
    _cli()
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    path, line = hostile_spec(tmp_path, f"__import__('os').system('touch {SENTINEL}')", "equation")
    proc = subprocess.run(
        [sys.executable, "-m", "modelgen", "show", str(path), "--json"],
        capture_output=True, text=True, cwd=run_dir, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 1
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("modelgen: error: "), proc.stderr
    assert f"{path}:{line}: [equations] v:" in lines[0] and "__import__" in lines[0]
    assert list(run_dir.iterdir()) == []  # nothing written, nothing touched
    assert not (tmp_path / SENTINEL).exists()


def test_an_array_of_tables_is_located_too(tmp_path):
    """A ``[[name]]`` table (no spec has one) was skipped by the line scanner, so the unknown
    key it makes had no line (found by tests/model/test_parser_fuzz.py)."""
    path = write(tmp_path, BASE + '\n[[claims.settling]]\ntext = "x"\n')
    line = len(BASE.splitlines()) + 2
    assert_rejected(path, "claims: unknown top-level key", line=line)
