"""The generated chapter 6 firmware (float C): the STA step and the PD + dead-zone law against
the numpy reference (1e-5 in float) and the integer pulses exactly; the example main.c builds
and runs; avr-gcc builds it for the ATmega2560 when installed."""

from __future__ import annotations

import ctypes
import dataclasses
import math
import shutil
import subprocess

import numpy as np
import pytest

from modelgen.codegen.firmware import (
    FIRMWARE_DIR,
    firmware_builds,
    firmware_hash,
    render_firmware,
    render_firmware_module,
)
from modelgen.codegen.targets import TARGETS, WARNING_FLAGS
from modelgen.controllers.pd_deadzone import SampledLaw
from modelgen.controllers.sta_discrete import sta_step, substeps
from modelgen.controllers.sta_implicit import implicit_step
from modelgen.model.thrusters import DeadZoneCompensation, t100_curve

M = "thesis_6_6_pd"
F32 = ctypes.c_float


# -- the float module's ABI (firmware.h.jinja), for calling its pieces one by one -------------
class StaParams(ctypes.Structure):
    _fields_ = [("k1", F32), ("k2", F32), ("b", F32), ("dt", F32), ("substeps", ctypes.c_uint16),
                ("method", ctypes.c_uint8)]  # fmt: skip


class Sta(ctypes.Structure):
    _fields_ = [("gamma1", F32), ("gamma2", F32)]


class Esc(ctypes.Structure):
    _fields_ = [("c1", F32), ("c2", F32), ("k_pos", F32), ("k_neg", F32),
                ("lo", ctypes.c_uint16), ("hi", ctypes.c_uint16)]  # fmt: skip

    @classmethod
    def of(cls, comp) -> Esc:
        lo, hi = comp.esc_range
        return cls(comp.c1, comp.c2, comp.k_pos, comp.k_neg, int(lo), int(hi))


class FaultParams(ctypes.Structure):
    _fields_ = [("lo", F32 * 2), ("hi", F32 * 2), ("rate", F32 * 2), ("safe", F32 * 2),
                ("hold", ctypes.c_uint16), ("use_safe", ctypes.c_uint8)]  # fmt: skip


class Params(ctypes.Structure):
    _fields_ = [("sta", StaParams * 2), ("esc", Esc * 2), ("kp", F32 * 2), ("kd", F32 * 2),
                ("share_x", F32), ("on", ctypes.c_uint8 * 2), ("fault", FaultParams)]  # fmt: skip

    @classmethod
    def of(cls, law) -> Params:
        p = cls()
        for c in range(2):
            p.sta[c] = StaParams(law.k1, law.k2, law.b[c], law.dt, law.substeps[c], law.method)
            p.kp[c], p.kd[c] = law.kp[c], law.kd[c]
            p.on[c] = int("xz"[c] in law.axes)
        p.esc[0], p.esc[1] = Esc.of(law.comp_x), Esc.of(law.comp_z)
        p.share_x = law.share_x
        pol = law.policy_values()
        for key in ("lo", "hi", "rate", "safe"):
            getattr(p.fault, key)[:] = [float(v) for v in pol[key]]
        p.fault.hold, p.fault.use_safe = int(pol["hold"]), int(pol["use_safe"])
        return p


class Fault(ctypes.Structure):
    _fields_ = [("good", F32 * 2), ("held", F32 * 2), ("missed", ctypes.c_uint16 * 2),
                ("flags", ctypes.c_uint8 * 2), ("have", ctypes.c_uint8 * 2)]  # fmt: skip


class State(ctypes.Structure):
    _fields_ = [("sta", Sta * 2), ("fault", Fault)]


class FirmwareLib:
    """The compiled float module with typed entry points."""

    def __init__(self, path) -> None:
        self.dll = ctypes.CDLL(str(path))
        sig = {
            "pulse": (ctypes.c_uint16, [ctypes.POINTER(Esc), F32]),
            "sta_substeps": (ctypes.c_uint16, [F32, F32, F32, F32]),
            "sta_step": (None, [ctypes.POINTER(Sta), ctypes.POINTER(StaParams), F32]),
            "init": (None, [ctypes.POINTER(State)]),
            "step": (ctypes.c_int, [ctypes.POINTER(State), ctypes.POINTER(Params), F32 * 2,
                                    F32 * 2, F32 * 2, F32 * 2, ctypes.c_uint16 * 3]),
        }  # fmt: skip
        for name, (res, args) in sig.items():
            fn = getattr(self.dll, f"{M}_{name}")
            fn.restype, fn.argtypes = res, args
            setattr(self, name, fn)


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    root = tmp_path_factory.mktemp("fw")
    for rel, text in render_firmware().items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    return root / FIRMWARE_DIR / M


@pytest.fixture(scope="module")
def lib(source):
    if shutil.which("gcc") is None:
        pytest.skip("gcc is not installed")
    so = source / f"{M}.so"
    cmd = ["gcc", *WARNING_FLAGS, "-Wpedantic", "-Wconversion", "-O2", "-shared", "-fPIC",
           str(source / f"{M}.c"), "-o", str(so), "-lm"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return FirmwareLib(so)


def _f32(comp: DeadZoneCompensation) -> DeadZoneCompensation:
    """The compensation with its constants rounded to float, as the firmware holds them."""
    return DeadZoneCompensation(
        *(float(np.float32(v)) for v in (comp.c1, comp.c2, comp.k_pos, comp.k_neg)), comp.esc_range
    )


def _forces(comp: DeadZoneCompensation, rng) -> np.ndarray:
    """Random forces over the whole range, the dead-zone edges, the saturation limits and
    the forces that land exactly on a half microsecond."""
    lo, hi = comp.esc_range
    edges = [0.0, 1e-30, -1e-30, 1e-7, -1e-7]
    sat = [(hi - 1500 - comp.c1) * comp.k_pos, (lo - 1500 + comp.c2) * comp.k_neg]
    ties = [(p + 0.5 - 1500 - comp.c1) * comp.k_pos for p in range(1552, 1600)]
    ties += [(p + 0.5 - 1500 + comp.c2) * comp.k_neg for p in range(1400, 1497)]
    near = [s * (1 + d) for s in sat for d in (-1e-6, 0, 1e-6)]
    return np.concatenate([rng.uniform(-40, 40, 3000), rng.normal(0, 0.3, 2000), edges, sat,
                           near, ties, [1e6, -1e6]]).astype(np.float32)  # fmt: skip


@pytest.mark.parametrize(("c1", "c2"), [(51.0, 12.0), (55.0, 2.0)])
def test_pulse_is_exactly_the_reference_integer(lib, c1, c2):
    comp = _f32(DeadZoneCompensation.for_curve(t100_curve(), c1, c2))
    esc = Esc.of(comp)
    forces = _forces(comp, np.random.default_rng(int(c1)))
    got = np.array([lib.pulse(ctypes.byref(esc), F32(f)) for f in forces])
    assert np.array_equal(got, comp.pulse(forces, dtype=np.float32))
    assert got.min() == 1100 and got.max() == 1900 and 1500 in got
    assert not np.any((got > 1500 - c2) & (got < 1500 + c1) & (got != 1500))
    # the double-precision reference agrees except on a float rounding of a half-microsecond tie
    exact = comp.pulse(forces.astype(float))
    p64 = np.clip(comp.pulse_real(forces.astype(float)), 1100, 1900)
    tie = np.abs(p64 - np.floor(p64) - 0.5) < 1e-3
    assert np.array_equal(got[~tie], exact[~tie]) and tie.sum() < 200


def test_a_nan_force_stops_the_thruster(lib):
    esc = Esc.of(DeadZoneCompensation.for_curve(t100_curve(), 51.0, 12.0))
    assert lib.pulse(ctypes.byref(esc), F32(math.nan)) == 1500


def test_substep_rule_matches_the_reference(lib):
    rng = np.random.default_rng(3)
    for _ in range(500):
        k1, k2, dt, b = (
            float(np.float32(v))
            for v in (
                rng.uniform(0.1, 100),
                rng.uniform(0.1, 100),
                rng.uniform(1e-3, 0.1),
                10 ** rng.uniform(0, 4),
            )
        )
        rate = max(math.sqrt(k2 * b / 2), k1 * math.sqrt(b) * 0.6351247)
        if abs(dt * rate - round(dt * rate)) < 1e-3:  # a float rounding away from the ceiling
            continue
        assert lib.sta_substeps(k1, k2, b, dt) == substeps(k1, k2, b, dt)


def test_sta_step_matches_the_reference_to_1e_5(lib):
    rng = np.random.default_rng(4)
    for _ in range(400):
        k1, k2 = rng.uniform(0.5, 90), rng.uniform(0.5, 60)
        b, dt = 10 ** rng.uniform(1, 3.5), rng.choice([0.01, 0.02, 1 / 30, 0.05])
        g, y = rng.normal(0, 0.3, 2), rng.normal(0, 0.3)
        vals = [float(np.float32(v)) for v in (k1, k2, b, dt, g[0], g[1], y)]
        k1, k2, b, dt, g0, g1, y = vals
        n = substeps(k1, k2, b, dt)
        st = Sta(g0, g1)
        lib.sta_step(ctypes.byref(st), ctypes.byref(StaParams(k1, k2, b, dt, n)), y)
        ref = sta_step(np.array([g0, g1]), y, k1, k2, b, dt, n)
        got = np.array([st.gamma1, st.gamma2])
        assert np.all(np.abs(got - ref) <= 1e-5 * np.maximum(1.0, np.abs(ref))), (vals, got, ref)


@pytest.mark.parametrize("method, form", [(1, "sigmoid"), (2, "sign")])
def test_implicit_sta_step_matches_the_reference_to_1e_5(lib, method, form):
    """The firmware's implicit updates (method 1: Newton, 2: the closed form) against
    modelgen.controllers.sta_implicit in double on the same float numbers."""
    rng = np.random.default_rng(6)
    for _ in range(400):
        k1, k2 = rng.uniform(0.5, 90), rng.uniform(0.5, 60)
        b, dt = 10 ** rng.uniform(1, 3.5), rng.choice([0.01, 0.02, 1 / 30, 0.05])
        g, y = rng.normal(0, 0.3, 2), rng.normal(0, 0.3)
        vals = [float(np.float32(v)) for v in (k1, k2, b, dt, g[0], g[1], y)]
        k1, k2, b, dt, g0, g1, y = vals
        st = Sta(g0, g1)
        lib.sta_step(ctypes.byref(st), ctypes.byref(StaParams(k1, k2, b, dt, 0, method)), y)
        ref = implicit_step(np.array([g0, g1]), y, k1, k2, b, dt, form)
        got = np.array([st.gamma1, st.gamma2])
        assert np.all(np.abs(got - ref) <= 1e-5 * np.maximum(1.0, np.abs(ref))), (vals, got, ref)


@pytest.mark.parametrize(
    "command, sta",
    [
        ("force", "explicit"),
        ("pulse", "explicit"),
        ("force", "implicit"),
        ("force", "implicit_sign"),
    ],  # fmt: skip
)
def test_whole_step_matches_the_sampled_law(lib, command, sta):
    from modelgen.controllers.scenario import load_scenario

    case = "pd_2d" if sta == "explicit" else f"pd_2d_{sta}"
    fields = {**load_scenario("thesis-6.6").case(case).fields, "command": command}
    law = SampledLaw.from_fields(fields, (1882.0, 2596.0), 0.02, t100_curve())
    law = dataclasses.replace(law, comp_x=_f32(law.comp_x), comp_z=_f32(law.comp_z))
    params, state, gamma = Params.of(law), State(), np.zeros((2, 2))
    lib.init(ctypes.byref(state))
    rng = np.random.default_rng(5)
    force, pwm = (F32 * 2)(), (ctypes.c_uint16 * 3)()
    for k in range(300):
        meas = np.float32(rng.normal(0, 0.5, 2))
        r, rd = np.float32(rng.normal(0, 0.5, 2)), np.float32(rng.normal(0, 0.1, 2))
        lib.step(ctypes.byref(state), ctypes.byref(params), (F32 * 2)(*meas),
                         (F32 * 2)(*r), (F32 * 2)(*rd), force, pwm)  # fmt: skip
        gamma, f_ref, _ = law.step(gamma, meas.astype(float), r.astype(float), rd.astype(float))
        got = np.array(force[:])
        assert np.all(np.abs(got - f_ref) <= 1e-5 * np.maximum(1.0, np.abs(f_ref))), k
        # the pulses are exactly the reference's integer map of the firmware's own force
        share = np.float32(law.share_x) * np.float32(got[0])
        expect = [law.comp_x.pulse(share, dtype=np.float32)] * 2
        expect.append(law.comp_z.pulse(np.float32(got[1]), dtype=np.float32))
        assert list(pwm) == [int(v) for v in expect], k


def test_example_main_builds_warning_free_and_runs(source):
    if shutil.which("gcc") is None:
        pytest.skip("gcc is not installed")
    exe = source / "main"
    cmd = ["gcc", *WARNING_FLAGS, "-Wpedantic", f"-I{source}", str(source / "main.c"),
           str(source / f"{M}.c"), "-o", str(exe), "-lm"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    assert out.count("pwm = ") == 5


def test_atmega2560_build_when_avr_gcc_is_installed(source, tmp_path):
    t = TARGETS["atmega2560"]
    if shutil.which(t.compiler) is None:
        pytest.skip(f"{t.compiler} is not installed")
    cmd = [t.compiler, *WARNING_FLAGS, *t.flags, f"-I{source}", "-c", str(source / f"{M}.c"),
           "-o", str(tmp_path / "fw.o")]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_generation_is_deterministic():
    assert render_firmware() == render_firmware()


def test_a_whole_build_renders_the_firmware_and_a_partial_one_keeps_it(tmp_path):
    from modelgen.codegen.plan import BuildOptions, _firmware

    tree: dict[str, bytes] = {}
    entry = _firmware(BuildOptions(out_dir=tmp_path), False, None, tree)
    assert set(entry[M]["files"]) == set(render_firmware()) == set(tree)
    assert entry[M]["precision"] == "float"
    assert entry[M]["input_hash"] == firmware_hash(firmware_builds()[0])
    for rel, data in tree.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_bytes(data)
    kept: dict[str, bytes] = {}
    again = _firmware(BuildOptions(out_dir=tmp_path), True, {"firmware": entry}, kept)
    assert again == entry and kept == tree
    assert _firmware(BuildOptions(out_dir=tmp_path), True, None, {}) == {}


def test_the_shipped_firmware_is_the_scenarios_firmware_case_through_the_protocol():
    """thesis-6.6 names the case (``[experiment] firmware_case``); its kind's sampled law
    gives the module's name, templates and the example's numbers."""
    (build,) = firmware_builds()
    assert (build.module, build.scenario, build.case) == (M, "thesis-6.6", "pd_2d")
    assert build.law.kp == (0.1, 3.5) and build.law.kd == (0.5, 0.05)  # section 6.6.2
    main = render_firmware()[f"{FIRMWARE_DIR}/{M}/main.c"]
    assert "thesis-6.6 case pd_2d (section 6.6.2) on the T100 curve" in main
    assert "params.kp[1] = 3.5f;" in main and "params.kd[0] = 0.5f;" in main


def test_the_double_rendering_is_the_same_templates_in_double_and_builds_strictly(tmp_path):
    (build,) = firmware_builds()
    files = render_firmware_module(build, "double", "fw64")
    assert set(files) == {"fw64.h", "fw64.c"}
    src = files["fw64.c"]
    assert "typedef double fw64_real;" in files["fw64.h"]
    assert "tanh(" in src and "tanhf" not in src and "0.5f" not in src
    # the same printed right-hand side, suffixes aside
    flt = render_firmware_module(build)[f"{M}.c"]
    strip = lambda t: t.replace(M, "m").replace("fw64", "m").replace("f(", "(")  # noqa: E731
    assert strip(flt).count("tanh(") == strip(src).count("tanh(")
    if shutil.which("gcc") is None:
        pytest.skip("gcc is not installed")
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    cmd = ["gcc", *WARNING_FLAGS, "-Wpedantic", "-Wconversion", "-c", str(tmp_path / "fw64.c"),
           "-o", str(tmp_path / "fw64.o")]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_a_nan_depth_reading_holds_its_channel_and_reports_after_hold(lib):
    """The firmware's fault policy, per channel (the header's "fault policy"): a NaN depth
    reading holds the depth force and the depth STA, the x channel steps on, and after more
    than ``hold`` bad samples in a row the step returns the fault status."""
    from modelgen.controllers.faults import FAULT_STATUS, policy_for
    from modelgen.controllers.pd_deadzone import MEASURED
    from modelgen.controllers.scenario import load_scenario

    sc = load_scenario("thesis-6.6")
    policy = policy_for([("meas", MEASURED)], 2, sc.faults, "thesis-6.6 pd_2d")
    law = SampledLaw.from_fields(sc.case("pd_2d").fields, (1882.0, 2596.0), 0.02, t100_curve(),
                                 policy)  # fmt: skip
    params, state = Params.of(law), State()
    hold = int(law.policy_values()["hold"])
    lib.init(ctypes.byref(state))
    force, pwm = (F32 * 2)(), (ctypes.c_uint16 * 3)()
    r, rd = (F32 * 2)(0.1, 0.2), (F32 * 2)(0.0, 0.0)

    def step(x: float, z: float) -> int:
        return lib.step(ctypes.byref(state), ctypes.byref(params), (F32 * 2)(x, z), r, rd,
                        force, pwm)  # fmt: skip

    assert step(0.0, 0.0) == 0
    good_z, sta_z = force[1], (state.sta[1].gamma1, state.sta[1].gamma2)
    statuses, fx = [], []
    for k in range(hold + 3):
        statuses.append(step(0.01 * (k + 1), math.nan))
        fx.append(force[0])
        assert force[1] == good_z and (state.sta[1].gamma1, state.sta[1].gamma2) == sta_z
        assert math.isfinite(state.sta[1].gamma1) and math.isfinite(state.sta[1].gamma2)
    assert statuses == [0] * hold + [FAULT_STATUS] * 3
    assert len(set(fx)) > 1  # the x channel kept stepping on its own readings
    assert step(0.0, 0.0) == 0 and state.fault.missed[1] == 0  # the fault ends
