"""The tuner's toy problem: the filtered PD plug-in on a damped double integrator."""

from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
TOY = HERE / "data" / "toy-pd-tune.toml"
PLUGIN = HERE.parent / "verify" / "toy" / "filtered_pd.py"
#: The cost whose closed form test_optimum.py minimises: 12 s x mse = int |e|^2 dt.
OBJECTIVE = "12*mse + 0.1*control_energy"


@pytest.fixture
def toy_spec():
    """A TuneSpec factory on the toy scenario (kp, kd on log scales)."""
    from modelgen.tune.problem import TuneSpec, parse_expression, parse_range

    def make(**kw):
        ranges = kw.pop("ranges", ("kp=0.1:30,log", "kd=0.1:30,log"))
        return TuneSpec(str(TOY), "pd", tuple(parse_range(r) for r in ranges),
                        parse_expression(kw.pop("objective", OBJECTIVE)),
                        plugins=(str(PLUGIN),), **kw)  # fmt: skip

    return make
