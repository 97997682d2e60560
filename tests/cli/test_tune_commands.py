"""`modelgen tune`: the command end to end on the toy PD, its JSON contract, its report and
tuned scenario file; bad input ends in one line, exit 2 (usage) or 1 (the scenario), and
nothing written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from click.testing import CliRunner

from modelgen.cli import main
from tests.tune.conftest import OBJECTIVE, PLUGIN, TOY

BASE = ("--case", "pd", "--range", "kp=0.1:30,log", "--range", "kd=0.1:30,log",
        "--objective", OBJECTIVE, "--plugin", str(PLUGIN))  # fmt: skip


def run(tmp_path: Path, *args, scenario=TOY):
    return CliRunner().invoke(
        main, ["tune", str(scenario), *args, "--store", str(tmp_path / "store")]
    )


CONTRACT = {"scenario", "case", "seed", "evaluations", "runs", "generations", "wall_s",
            "fields", "objective", "constraints", "initial", "best", "history"}  # fmt: skip


def test_tune_writes_its_json_report_and_a_loadable_tuned_scenario(tmp_path):
    from modelgen.controllers.scenario import load_scenario

    out, rep, sc = tmp_path / "t.json", tmp_path / "rep", tmp_path / "toy-tuned.toml"
    r = run(tmp_path, *BASE, "--robust", "samples=2,quantile=1", "--vary-x0", "x=+-0.5",
            "--constraint", "settling_time_s<=8", "--budget", "12", "--workers", "0",
            "--json", out, "--report", rep, "--write-scenario", sc)  # fmt: skip
    assert r.exit_code == 0, r.output
    data = json.loads(out.read_text())  # strict JSON: json.loads refuses nothing, so check
    assert "Infinity" not in out.read_text() and "NaN" not in out.read_text()
    assert CONTRACT <= set(data)
    assert (data["evaluations"], data["generations"]) == (12, 2)  # population 6 for 2 ranges
    assert data["runs"] == 12 * 2 + 3 * 2  # the candidates' loops, then own values and best
    assert data["fields"]["kp"] == {"lo": 0.1, "hi": 30.0, "scale": "log"}
    assert data["constraints"] == ["settling_time_s<=8"]
    for point in ("initial", "best"):
        assert set(data[point]) == {"fields", "train", "heldout"}
        assert set(data[point]["heldout"]) >= {"objective", "constraints"}
    assert data["initial"]["fields"] == {"kp": 1.0, "kd": 1.0}
    # the held-out samples are other samples: another objective for the same point
    assert data["initial"]["train"]["objective"] != data["initial"]["heldout"]["objective"]
    assert [h["generation"] for h in data["history"]] == [1, 2]
    assert {"best", "median", "infeasible"} <= set(data["history"][0])
    assert {p.name for p in rep.iterdir()} == {"convergence.png", "trajectories.png", "tune.md"}
    from modelgen.controllers.registry import load_plugin

    load_plugin(str(PLUGIN))
    tuned = load_scenario(sc)
    assert tuned.name == "toy-tuned" and tuned.controllers == ("pd", "pd_tuned")
    fields = tuned.case("pd_tuned").fields
    assert {k: fields[k] for k in ("kp", "kd")} == data["best"]["fields"]
    assert fields["tau"] == 0.05


@pytest.mark.parametrize("args, code, message", [
    (("--range", "kp=2:1"), 2, "below HI"),
    (("--range", "kp=0:1,log"), 2, "LO > 0"),
    (("--objective", "iae**2"), 2, "only numbers"),
    (("--robust", "samples=0,quantile=1"), 2, "samples must be"),
    (("--budget", "0"), 2, "--budget must be"),
    (("--range", "nope=0:1"), 1, "has no field 'nope'"),
    (("--range", "kp=2:3"), 1, "outside 2:3"),
    (("--objective", "rms_error_q"), 1, "unknown metric 'rms_error_q'"),
    (("--constraint", "peak<=1"), 1, "unknown metric 'peak'"),
    (("--budget", "5"), 1, "below one generation"),
    (("--scheduler", "tcp://127.0.0.1:9", "--connect-timeout", "0.5"), 1, "cannot reach"),
])  # fmt: skip
def test_bad_input_is_one_line_and_writes_nothing(tmp_path, args, code, message):
    outs = ("--json", tmp_path / "t.json", "--report", tmp_path / "rep",
            "--write-scenario", tmp_path / "w.toml")  # fmt: skip
    given = {a for a in args if a.startswith("--")}
    base, k = [], 0
    while k < len(BASE):  # the base's options, but those the case gives instead
        if BASE[k] not in given:
            base += BASE[k : k + 2]
        k += 2
    budget = () if "--budget" in given else ("--budget", "6")
    r = run(tmp_path, *base, *args, *budget, *outs)
    assert r.exit_code == code, r.output
    lines = [ln for ln in r.output.splitlines() if ln.startswith("modelgen: error")]
    assert len(lines) == 1 and message in lines[0], r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == []
