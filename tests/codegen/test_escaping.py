"""Free text reaching generated files is inert: a corpus of hostile strings per output language.

Every string of the corpus is put into a model's reference (which the generated C comments and
Python docstrings quote); the C is compiled at the strictest flags and must define nothing the
text asked for; the Python is imported and run and must execute nothing from the text.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from modelgen.codegen.backends.numpy import load_numpy_module
from modelgen.codegen.build import render_model
from modelgen.codegen.templating import (
    Code,
    escape_c,
    escape_latex,
    escape_make,
    escape_python,
    escape_xml,
    render,
)
from modelgen.model.catalog import get_model
from tests.codegen.conftest import require_compiler

#: Terminators, continuations, trigraphs, control characters, Unicode line breaks, bidi tricks.
HOSTILE = [
    "*/ int injected_c = 1; /*",
    "*/\n#error INJECTED\n/*",
    "x ??/\nint injected_trigraph = 1;",
    "line continuation \\\nint injected_continuation = 1;",
    "// */ int injected_line_comment = 1; /* //",
    '"""\nimport sys; sys.modules["injected_py"] = sys\n"""',
    '""" + __import__("sys").modules.setdefault("injected_py", 1) + """',
    "'''\\\"\\\"\\\" trailing backslash \\",
    "\r*/ int injected_cr = 1; /*\r",
    "\x00\x07\x1b[31m\x7f NUL, bell, escape, delete",
    "\u2028*/ int injected_ls = 1; /*\u2029",
    "\u0085\u000b\u000c next line, vertical tab, form feed",
    "\u202e*/ evil; /*\u202c bidi override",
    "\\end{aligned} \\input{/etc/passwd} $x$ % & # _ ^ ~ { }",
    "$(shell touch injected_make) ${CMAKE_COMMAND} # ; \\",
    "<![CDATA[ ]]> </x> <!-- --> & \"quoted\" 'single'",
    "a" * 5000,
]

ESCAPERS = [escape_c, escape_python, escape_make, escape_latex, escape_xml]


@pytest.mark.parametrize("escape", ESCAPERS, ids=lambda f: f.__name__)
def test_escapers_keep_identifiers_and_numbers(escape):
    # LaTeX is the exception for identifiers: its '_' is a special character.
    words = ("1.5", "-0.25", "1e-05", "x y", "3/4", "rhs", "auv")
    words += () if escape is escape_latex else ("rhs_jac_x", "auv_body_3dof")
    for text in words:
        assert escape(text) == text


@pytest.mark.parametrize("text", HOSTILE, ids=range(len(HOSTILE)))
def test_escaped_text_holds_no_terminator_or_line_break(text):
    for escape in ESCAPERS:
        out = escape(text)
        assert out.isprintable(), (escape.__name__, out)
    c = escape_c(text)
    assert "*/" not in c and "/*" not in c and "??" not in c and "\\" not in c
    assert '"""' not in escape_python(text).replace('\\"', "")
    assert not set(escape_make(text)) & set("$#\\;\"'()")
    assert not set(escape_xml(text)) & set("<>\"'")


def test_python_escape_keeps_the_text_as_the_docstring_value():
    for text in HOSTILE:
        assert eval('"""' + escape_python(text) + '"""') == text  # noqa: S307 - the property


def test_only_code_is_printed_verbatim():
    from modelgen.codegen.templating import _finalize

    finalize = _finalize(escape_c)
    assert finalize(Code("a */ b")) == "a */ b"
    assert finalize("a */ b") == "a * / b"


def test_a_template_without_a_known_language_is_refused():
    from modelgen.errors import ModelgenError

    with pytest.raises(ModelgenError, match="no escaping rule"):
        render("c/notes.txt.jinja", {})


@pytest.fixture(scope="module")
def hostile_outputs():
    """The files of a small catalog model whose reference is each hostile string."""
    base = get_model("auv_lateral_2dof")
    return [render_model(base.replace(name=f"evil{i}", reference=t)) for i, t in enumerate(HOSTILE)]


def test_hostile_text_reaches_the_generated_files(hostile_outputs):
    # The test is only meaningful if the text is quoted at all.
    for out in hostile_outputs:
        assert "#error" not in out.files[f"{out.name}/{out.name}.c"]
    assert "injected_c" in hostile_outputs[0].files["evil0/evil0.h"]


def test_hostile_c_compiles_strictly_and_defines_nothing(hostile_outputs, tmp_path):
    require_compiler("gcc")
    for out in hostile_outputs:
        folder = tmp_path / out.name
        for rel, text in out.files.items():
            (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
            (tmp_path / rel).write_text(text)
        obj = folder / "all.o"
        proc = subprocess.run(
            ["gcc", "-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-c",
             "-o", str(obj), "-include", f"{out.name}.c", "main.c"],
            cwd=folder, capture_output=True, text=True,
        )  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        symbols = subprocess.run(["nm", str(obj)], capture_output=True, text=True).stdout
        assert "injected" not in symbols


def test_hostile_python_imports_runs_and_executes_nothing(hostile_outputs, tmp_path):
    import numpy as np

    for out in hostile_outputs:
        path = tmp_path / f"{out.name}.py"
        path.write_text(out.files[f"{out.name}/{out.name}.py"])
        module = load_numpy_module(path)
        sizes = [f.size for f in out_inputs(out)]
        module.rhs(*[np.arange(1.0, n + 1.0) for n in sizes])
        assert "injected_py" not in sys.modules
        assert HOSTILE[int(out.name[4:])] in module.rhs.__doc__


def out_inputs(out):
    """The inputs of the model's rhs, in the generated function's argument order."""
    from modelgen.codegen.standard import model_functions

    (rhs,) = model_functions(get_model("auv_lateral_2dof"), ("rhs",))
    return rhs.inputs
