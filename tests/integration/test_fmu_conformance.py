"""Conformance of the co-simulation master with third-party-style FMUs, against fmpy.simulate_fmu.

The FMUs are labsuite's own small C models (``tests/unit/cosim/conformance``: a time-event stair,
a bouncing ball with a state event, a feedthrough of every type including FMI 3 arrays, a model
that terminates, a resource-file reader, aliased value references across types), compiled in a
session fixture (the compiled libraries are cached in pytest's cache directory, keyed by the
SHA-256 of the sources). Each is run by labsuite's master and by ``fmpy.simulate_fmu`` with the
same step and output interval, FMI 2 and 3, co-simulation and model exchange.

Tolerances: co-simulation runs the same FMU code with the same communication points in both
importers, so the results agree to rounding (1e-9 relative, stated per assertion; integers and
booleans exactly). Model exchange uses different integrators (labsuite: Radau with rtol 1e-8,
atol 1e-10 and bisection of the event indicators to 1e-12 s; fmpy: CVode with rtol 1e-8), so
agreement is to the integrators' tolerance (1e-6 on the ball's height, whose dynamics between
bounces are polynomial; checked against the closed-form solution too).
"""

from __future__ import annotations

import importlib.util
import math
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from labsuite.cosim import Block, FMUBlock, Simulation, signals
from labsuite.errors import InputError, SimulationError

if shutil.which("gcc") is None and shutil.which("cc") is None:  # pragma: no cover - the CI image has gcc
    pytest.skip("no C compiler: the conformance FMUs cannot be built", allow_module_level=True)

CONF = Path(__file__).parents[1] / "unit" / "cosim" / "conformance"


def _build_module():
    spec = importlib.util.spec_from_file_location("cf_build", CONF / "build.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses resolve their module
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="session")
def cf(tmp_path_factory, request):
    """``{(model, fmi_version): path}`` of every conformance FMU, plus the builder module under ``"build"``."""
    build = _build_module()
    cache_provider = getattr(request.config, "cache", None)  # absent with -p no:cacheprovider: no reuse
    cache = (Path(cache_provider.mkdir("labsuite-conformance")) if cache_provider is not None
             else tmp_path_factory.mktemp("conformance-cache"))
    fmus = build.build_all(tmp_path_factory.mktemp("conformance"), cache)
    fmus["build"] = build
    return fmus


def _fmpy(path, interface, *, t_final_s, dt_s, start=None, inputs=None):
    import fmpy

    kw = dict(fmi_type="CoSimulation" if interface == "cs" else "ModelExchange", stop_time=t_final_s,
              step_size=dt_s, output_interval=dt_s, start_values=start or {}, input=inputs)
    if interface == "me":
        kw.update(solver="CVode", relative_tolerance=1e-8, record_events=False)
    return fmpy.simulate_fmu(str(path), **kw)


def _lab(path, interface, *, t_final_s, dt_s, start=None, blocks=(), wires=(), engine="auto", **kw):
    plant = FMUBlock(path, start_values=start, interface=interface, rtol=1e-8, atol=1e-10, **kw)
    return Simulation([plant, *blocks], list(wires), dt_s=dt_s).run(t_final_s=t_final_s, engine=engine)


CASES = [(v, i) for v in (2, 3) for i in ("cs", "me")]


@pytest.mark.parametrize(("version", "interface"), CASES)
@pytest.mark.parametrize("period_s", [1.0, 0.25])
def test_stair_time_events(cf, version, interface, period_s):
    # period 1 s: events on the communication grid; 0.25 s: between grid points (ME) / sub-steps (CS)
    path = cf[("stair", version)]
    r = _lab(path, interface, t_final_s=3.0, dt_s=0.1, start={"period": period_s})
    ref = _fmpy(path, interface, t_final_s=3.0, dt_s=0.1, start={"period": period_s})
    assert r.status == "ok" and r.unit("plant.counter") == ""
    np.testing.assert_array_equal(r.time_s, ref["time"])  # same grid (rtol 0: both t0 + k dt)
    np.testing.assert_array_equal(r["plant.counter"], ref["counter"])  # integers: exactly
    if interface == "me":  # counter = 1 + floor(t / period) after the event at t (post-event values recorded)
        np.testing.assert_array_equal(r["plant.counter"], 1 + np.floor(r.time_s / period_s + 1e-9))


def _ball_exact(t, *, h0=1.0, g=9.81, e=0.7, v_min=0.1):
    """Closed-form bouncing ball (the model's re-initialization h = 0, v = -e v, rest below v_min)."""
    starts, v_launch, h_launch = [0.0], [0.0], [h0]
    t_land = math.sqrt(2.0 * h0 / g)
    while t_land <= t[-1]:
        v_out = -e * (v_launch[-1] - g * (t_land - starts[-1]))
        starts.append(t_land)
        h_launch.append(0.0)
        if v_out < v_min:
            v_launch.append(None)  # at rest
            break
        v_launch.append(v_out)
        t_land += 2.0 * v_out / g
    k = np.searchsorted(starts, t, side="right") - 1
    h, v = np.zeros_like(t), np.zeros_like(t)
    for i, (ti, ki) in enumerate(zip(t, k, strict=True)):
        if v_launch[ki] is not None:
            dt = ti - starts[ki]
            h[i] = h_launch[ki] + v_launch[ki] * dt - 0.5 * g * dt ** 2
            v[i] = v_launch[ki] - g * dt
    return h, v, starts[1:]


@pytest.mark.parametrize(("version", "interface"), CASES)
def test_bouncing_ball_state_events(cf, version, interface):
    path = cf[("bouncing", version)]
    r = _lab(path, interface, t_final_s=2.0, dt_s=0.01)
    ref = _fmpy(path, interface, t_final_s=2.0, dt_s=0.01)
    assert r.status == "ok"
    if interface == "cs":  # same FMU solver and communication points: rounding only
        np.testing.assert_allclose(r["plant.h"], ref["h"], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(r["plant.v"], ref["v"], rtol=1e-9, atol=1e-12)
        return
    h, v, bounces = _ball_exact(r.time_s)
    assert len([b for b in bounces if b <= 2.0]) >= 4  # several re-initializations inside the run
    # Radau is exact on the polynomial flight; the error comes from locating the bounces (1e-12 s)
    np.testing.assert_allclose(r["plant.h"], h, rtol=0, atol=1e-6)
    np.testing.assert_allclose(r["plant.v"], v, rtol=0, atol=1e-6)
    np.testing.assert_allclose(r["plant.h"], ref["h"], rtol=0, atol=1e-5)  # fmpy CVode (rtol 1e-8)
    np.testing.assert_allclose(r["plant.v"], ref["v"], rtol=0, atol=1e-4)
    assert r.metadata["blocks"]["plant"]["parameters"]["event_time_tolerance_s"] == 1e-12


@pytest.mark.parametrize(("version", "interface"), CASES)
def test_step_events(cf, version, interface):
    # CompletedIntegratorStep asks for event mode once x = t passed the next multiple of 0.25 s; the
    # master calls it at every communication point (as fmpy does), the FMU's CS solver at its sub-steps
    path = cf[("stepevent", version)]
    r = _lab(path, interface, t_final_s=2.0, dt_s=0.1)
    ref = _fmpy(path, interface, t_final_s=2.0, dt_s=0.1)
    np.testing.assert_array_equal(r["plant.hits"], ref["hits"].astype(float))
    np.testing.assert_allclose(r["plant.x"], ref["x"], rtol=1e-9, atol=1e-12)
    if interface == "me":  # seen at the first communication point at or after each multiple of 0.25 s
        np.testing.assert_array_equal(r["plant.hits"], np.floor(r.time_s / 0.25 + 1e-9))


# -- feedthrough of every type --------------------------------------------------------------------
FT3_SCALARS = {"f64": "real", "f64d": "real", "f32": "real", "i8": "integer", "u8": "integer", "i16": "integer",
               "u16": "integer", "i32": "integer", "u32": "integer", "i64": "integer", "u64": "integer",
               "bool": "boolean", "enum": "integer"}
FT2_SCALARS = {"f64": "real", "f64d": "real", "int": "integer", "bool": "boolean", "enum": "integer"}
NP_TYPES = {"f64": np.float64, "f64d": np.float64, "f32": np.float32, "i8": np.int8, "u8": np.uint8,
            "i16": np.int16, "u16": np.uint16, "i32": np.int32, "u32": np.uint32, "i64": np.int64, "u64": np.uint64,
            "bool": np.bool_, "enum": np.int64, "int": np.int32}


def _u(name: str, k: np.ndarray) -> np.ndarray:
    """The driven value of input ``u_<name>`` at step k (exactly representable in the input's type)."""
    if name in ("f64", "f64d"):
        return np.sin(0.3 * k) + (0.5 if name == "f64d" else 0.0)
    if name == "f32":
        return np.asarray(np.float32(0.25) * k, dtype=np.float64)
    if name == "bool":
        return (k % 2).astype(float)
    if name == "enum":
        return 1.0 + k % 3
    if name.startswith("u"):
        return (k * 7) % 200 + (2 ** 40 if name == "u64" else 0)
    return (k * 5) % 23 - 11.0


class Source(Block):
    """Typed outputs driving the feedthrough's inputs (and its arrays)."""

    def __init__(self, kinds: dict[str, str], dt_s: float, arrays: dict[str, int]):
        self.name = "src"
        self.kinds, self.dt_s, self.arrays = kinds, dt_s, arrays
        outs = [(f"u_{n}", "", "", kind) for n, kind in kinds.items()]
        outs += [(f"u_{a}[{e}]", "", "", "real") for a, elems in arrays.items() for e in elems]
        self.outputs = signals(outs)

    def step(self, t_s, u):
        k = np.array([round(t_s / self.dt_s)])
        vals = [float(_u(n, k)[0]) for n in self.kinds]
        vals += [float(_arr(j, i, k[0])) for j, elems in enumerate(self.arrays.values()) for i in range(len(elems))]
        return np.array(vals)


def _arr(j: int, i: int, k):
    """Element i (row-major) of the j-th array input at step k."""
    return k * (i + 1) + 10.0 * j


@pytest.mark.parametrize(("version", "interface"), CASES)
def test_feedthrough_every_type(cf, version, interface):
    import fmpy  # noqa: F401 - reference importer

    path = cf[("feedthrough", version)]
    scal = FT3_SCALARS if version == 3 else FT2_SCALARS
    # FMI 3 arrays: Float64[3], Float64[n] (structural parameter n = 3), Float64[2, 3] (1-based, row-major names)
    mat = [f"{r},{c}" for r in (1, 2) for c in (1, 2, 3)]
    arrays = {"arr": ["1", "2", "3"], "vec": ["1", "2", "3"], "mat": mat} if version == 3 else {}
    dt, tf = 0.1, 2.0
    src = Source(scal, dt, arrays)
    wires = [f"src.{s.name} -> plant.{s.name}" for s in src.outputs]
    r = _lab(path, interface, t_final_s=tf, dt_s=dt, blocks=[src], wires=wires, start={"u_str": "labsuite"})
    assert r.status == "ok"
    plant = r.metadata["blocks"]["plant"]["parameters"]
    assert set(plant["not_on_bus"]) == {"u_str", "y_str"} and plant["real_only_fast_path"] is False
    k = np.arange(len(r.time_s))
    # fmpy's input table (fmpy takes no array inputs: the arrays are checked against their driven values)
    dtype = [("time", np.float64)] + [(f"u_{n}", NP_TYPES[n]) for n in scal]
    table = np.zeros(len(k), dtype=dtype)
    table["time"] = r.time_s
    for n in scal:
        table[f"u_{n}"] = _u(n, k).astype(NP_TYPES[n])
    ref = _fmpy(path, "cs", t_final_s=tf, dt_s=dt, inputs=table)
    for n, kind in scal.items():
        y = r[f"plant.y_{n}"]
        # the master's convention, in CS and ME: outputs at t_{k+1} reflect the inputs held over [t_k, t_{k+1});
        # at t0 the inputs are applied in initialization mode (y(0) = u(0)); fmpy's co-simulation does the same
        expected = np.concatenate([_u(n, k[:1]), _u(n, k[:-1])])
        if kind == "real":
            np.testing.assert_allclose(y, ref[f"y_{n}"], rtol=1e-9, atol=0, err_msg=n)
            np.testing.assert_allclose(y, expected, rtol=1e-7 if n == "f32" else 1e-15, atol=0, err_msg=n)
        else:
            np.testing.assert_array_equal(y, ref[f"y_{n}"].astype(float), err_msg=n)
            np.testing.assert_array_equal(y, expected, err_msg=n)
        assert r.metadata["descriptions"] is not None
    if interface == "me":  # fmpy's ME records the inputs at the current time: its y(t_k) is the master's y(t_k+1)
        ref_me = _fmpy(path, "me", t_final_s=tf, dt_s=dt, inputs=table)
        for n in scal:
            np.testing.assert_allclose(r[f"plant.y_{n}"][1:], ref_me[f"y_{n}"][:-1].astype(float), rtol=1e-9,
                                       atol=0, err_msg=n)
    for j, (a, elems) in enumerate(arrays.items()):
        for i, e in enumerate(elems):
            drive = _arr(j, i, k)
            np.testing.assert_array_equal(r[f"plant.y_{a}[{e}]"], np.concatenate([drive[:1], drive[:-1]]),
                                          err_msg=f"{a}[{e}]")
    if version == 3:  # fmpy returns the matrix output as (time, 2, 3): the same row-major elements
        np.testing.assert_array_equal(ref["y_mat"][0], [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])


def test_integer_input_refuses_a_non_integer_value_at_run_time(cf):
    class Bad(Block):
        name = "src"
        outputs = signals([("u_int", "", "", "integer")])

        def step(self, t_s, u):
            return np.array([2.5 if t_s > 0.25 else 1.0])

    path = cf[("feedthrough", 2)]
    with pytest.raises(SimulationError) as info:
        _lab(path, "cs", t_final_s=1.0, dt_s=0.1, blocks=[Bad()], wires=["src.u_int -> plant.u_int"])
    assert "u_int = 2.5" in str(info.value) and "not an integer" in str(info.value)
    assert info.value.time_s == pytest.approx(0.3, abs=1e-12) and info.value.partial is not None


def test_wiring_checks_value_types(cf):
    class Real(Block):
        name = "src"
        outputs = signals([("x", "")])

        def step(self, t_s, u):
            return np.zeros(1)

    plant = FMUBlock(cf[("feedthrough", 3)])
    with pytest.raises(InputError) as info:
        Simulation([plant, Real()], ["src.x -> plant.u_i8", "src.x -> plant.u_bool"], dt_s=0.1)
    text = str(info.value)
    assert "type mismatch, output 'src.x' is real but input 'plant.u_i8' is integer" in text
    assert "input 'plant.u_bool' is boolean" in text
    # an FMU's integer output may drive another FMU's real input (exact); stair -> feedthrough
    stair = FMUBlock(cf[("stair", 3)], name="stair")
    ft = FMUBlock(cf[("feedthrough", 3)], name="ft")
    r = Simulation([stair, ft], ["stair.counter -> ft.u_f64", "stair.counter -> ft.u_i32"],
                   dt_s=0.5).run(t_final_s=3.0)
    for y in ("ft.y_i32", "ft.y_f64"):  # y(0) = u(0) (initialization mode), then the input held over the step
        np.testing.assert_array_equal(r[y], np.concatenate([r["stair.counter"][:1], r["stair.counter"][:-1]]))


# -- termination ------------------------------------------------------------------------------------
@pytest.mark.parametrize(("version", "interface"), CASES)
@pytest.mark.parametrize("t_stop_s", [0.55, 0.5])
def test_fmu_requested_termination_ends_the_run_ok(cf, version, interface, t_stop_s):
    path = cf[("terminate", version)]
    r = _lab(path, interface, t_final_s=1.0, dt_s=0.1, start={"t_stop": t_stop_s})
    assert r.status == "ok" and r.ok
    assert r.message.startswith(f"terminated by FMU 'plant' at t = {t_stop_s:g} s")
    assert r.metadata["terminated"]["time_s"] == pytest.approx(t_stop_s, abs=1e-9)
    # off the grid (0.55 s) the result ends at the last communication point reached (0.5 s); on it, there
    assert r.time_s[-1] == pytest.approx(0.5, abs=1e-12) and r.metadata["steps_done"] == 5
    ref = _fmpy(path, interface, t_final_s=1.0, dt_s=0.1, start={"t_stop": t_stop_s})
    m = min(len(r.time_s), int(np.sum(ref["time"] <= 0.5 + 1e-9)))
    np.testing.assert_allclose(r["plant.x"][:m], ref["x"][:m], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("version", [2, 3])
def test_termination_in_the_compiled_engine(cf, version):
    path = cf[("terminate", version)]
    r_c = _lab(path, "cs", t_final_s=1.0, dt_s=0.1, start={"t_stop": 0.5}, outputs=["x"], engine="c")
    r_py = _lab(path, "cs", t_final_s=1.0, dt_s=0.1, start={"t_stop": 0.5}, outputs=["x"], engine="python")
    assert r_c.metadata["engine"] == "c" and r_c.status == "ok" and "terminated by FMU 'plant'" in r_c.message
    np.testing.assert_array_equal(r_c.time_s, r_py.time_s)
    np.testing.assert_allclose(r_c["plant.x"], r_py["plant.x"], rtol=1e-15, atol=0)  # same FMU calls


def test_termination_with_several_fmus_ends_all_at_the_same_point(cf):
    # Jacobi coupling: the stair advances to 0.5 s as well, and its row at 0.5 s is recorded
    term = FMUBlock(cf[("terminate", 3)], name="term", start_values={"t_stop": 0.5})
    stair = FMUBlock(cf[("stair", 2)], name="stair", start_values={"period": 0.25})
    r = Simulation([term, stair], [], dt_s=0.1).run(t_final_s=2.0)
    assert r.status == "ok" and "terminated by FMU 'term' at t = 0.5 s" in r.message
    assert r.time_s[-1] == pytest.approx(0.5, abs=1e-12)
    ref = _fmpy(cf[("stair", 2)], "cs", t_final_s=0.5, dt_s=0.1, start={"period": 0.25})
    np.testing.assert_array_equal(r["stair.counter"], ref["counter"].astype(float))


# -- resources and aliases ------------------------------------------------------------------------------
@pytest.mark.parametrize(("version", "interface"), CASES)
def test_resource_file_is_found(cf, version, interface):
    path = cf[("resource", version)]
    r = _lab(path, interface, t_final_s=0.3, dt_s=0.1)
    ref = _fmpy(path, interface, t_final_s=0.3, dt_s=0.1)
    np.testing.assert_array_equal(r["plant.value"], ref["value"])
    np.testing.assert_array_equal(r["plant.count"], ref["count"].astype(float))
    assert r["plant.value"][0] == 42.5 and r["plant.count"][0] == 7  # from resources/data.txt


@pytest.mark.parametrize("interface", ["cs", "me"])
@pytest.mark.parametrize("start", [{"k": 5}, {"p": 2.5}, {"flag": True, "k": -3}])
def test_aliased_value_references_across_types(cf, interface, start):
    # FMI 2 numbers value references per type: p (Real), k (Integer), flag (Boolean) all have vr 0
    path = cf[("alias", 2)]
    r = _lab(path, interface, t_final_s=0.2, dt_s=0.1, start=start)
    ref = _fmpy(path, interface, t_final_s=0.2, dt_s=0.1, start=start)
    for y in ("y_r", "y_k", "y_b"):
        np.testing.assert_array_equal(r[f"plant.{y}"], ref[y].astype(float), err_msg=y)
    p, k, flag = start.get("p", 1.5), start.get("k", 2), start.get("flag", False)
    assert (r["plant.y_r"][-1], r["plant.y_k"][-1], r["plant.y_b"][-1]) == (10 * p, 10 * k, float(flag))


# -- up-front refusals ----------------------------------------------------------------------------------
def _xml_fmu(cf, tmp_path, name, xml):
    return cf["build"].build_fmu("stair", 3, tmp_path, tmp_path / "cache", xml=xml, suffix=name, binary=False)


def test_scheduled_execution_only_is_refused_with_one_message(cf, tmp_path):
    xml = ('<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="3.0" modelName="se" '
           'instantiationToken="{x}"><ScheduledExecution modelIdentifier="se"/><ModelVariables>'
           '<Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>'
           '</ModelVariables><ModelStructure/></fmiModelDescription>')
    path = _xml_fmu(cf, tmp_path, "_se", xml)
    messages = set()
    for interface in ("auto", "cs", "me"):
        with pytest.raises(InputError) as info:
            FMUBlock(path, interface=interface)
        messages.add(str(info.value))
    assert len(messages) == 1 and "offers only Scheduled Execution" in messages.pop()


def test_unsupported_features_are_refused_up_front_naming_the_variable(cf, tmp_path):
    build = cf["build"]
    m = build.MODELS["stair"]
    xml = build.model_description(m, 3).replace(
        "  </ModelVariables>",
        '    <Clock name="tick" valueReference="9" causality="input" variability="discrete" intervalVariability='
        '"triggered"/>\n  </ModelVariables>')
    path = _xml_fmu(cf, tmp_path, "_clock", xml)
    with pytest.raises(InputError, match="clock variable\\(s\\) 'tick'"):
        FMUBlock(path)
    xml = build.model_description(m, 3).replace(
        "  </ModelVariables>",
        '    <Binary name="blob" valueReference="9" causality="output" variability="discrete"/>\n'
        "  </ModelVariables>").replace("  </ModelStructure>", '    <Output valueReference="9"/>\n  </ModelStructure>')
    path = _xml_fmu(cf, tmp_path, "_binary", xml)
    assert FMUBlock(path).parameters()["not_on_bus"] == ["blob"]  # left off the bus by default, and listed
    with pytest.raises(InputError, match="output 'blob' is a Binary variable"):
        FMUBlock(path, outputs=["counter", "blob"])
    ft = cf[("feedthrough", 3)]
    with pytest.raises(InputError) as info:
        FMUBlock(ft, start_values={"n": 4, "u_i8": 2.5, "u_bool": 3, "u_arr": [1.0, 2.0]}, outputs=["y_str"])
    text = str(info.value)
    assert "'n' is a structural parameter" in text
    assert "u_i8 = 2.5: 'u_i8' is Int8: expected an integer" in text
    assert "'u_bool' is Boolean: expected true/false" in text
    assert "'u_arr' has shape (3,): expected 3 value(s)" in text
    assert "output 'y_str' is a String variable" in text


# -- the command line: a TOML system description ----------------------------------------------------
SYSTEM = """
[simulation]
dt_s = 0.1
t_final_s = 2.0
seed = 3
out = "result.npz"
divergence_bounds = {{ "ft.y_f64" = 100.0 }}

[[fmu]]
name = "ft"
path = "{ft}"
interface = "{interface}"
start_values = {{ u_str = "from TOML" }}

[[fmu]]
name = "stair"
path = "{stair}"
start_values = {{ period = 0.5 }}

[[block]]
name = "ref"
type = "reference"
signals = {{ u = {{ unit = "", steps = [[0.0, 1.0], [0.55, 30.0]] }} }}

[[block]]
name = "sat"
type = "saturation"
limits = {{ u = ["", -5.0, 5.0] }}

[wiring]
connections = ["ref.u -> sat.u", "sat.u -> ft.u_f64", "stair.counter -> ft.u_int"]
"""


@pytest.mark.parametrize("interface", ["cs", "me"])
def test_cli_runs_a_toml_system_description(cf, tmp_path, interface, capsys):
    from labsuite.cli import main
    from labsuite.cosim import load_npz

    for key in (("feedthrough", 2), ("stair", 3)):
        shutil.copy(cf[key], tmp_path / cf[key].name)
    toml = tmp_path / "system.toml"
    toml.write_text(SYSTEM.format(ft="feedthrough_fmi2.fmu", stair="stair_fmi3.fmu", interface=interface))
    assert main(["simulate", str(toml)]) == 0
    text = capsys.readouterr().out
    assert "system.toml: ok" in text and "wrote" in text
    r = load_npz(tmp_path / "result.npz")
    assert r.status == "ok" and r.metadata["blocks"]["ft"]["parameters"]["interface"] == interface
    drive = np.where(r.time_s >= 0.55, 5.0, 1.0)  # the reference steps to 30, saturated at 5
    np.testing.assert_array_equal(r["ft.y_f64"], np.concatenate([drive[:1], drive[:-1]]))
    counter = 1 + np.floor(r.time_s / 0.5 + 1e-9)
    np.testing.assert_array_equal(r["stair.counter"], counter)
    np.testing.assert_array_equal(r["ft.y_int"], np.concatenate([counter[:1], counter[:-1]]))
    assert r.metadata["blocks"]["ft"]["parameters"]["start_values"] == {"u_str": "from TOML"}


def test_cli_lists_every_problem_of_a_system_description(cf, tmp_path, capsys):
    from labsuite.cli import main

    shutil.copy(cf[("stair", 2)], tmp_path / "stair.fmu")
    toml = tmp_path / "bad.toml"
    toml.write_text("""
[simulation]
dt_s = 0.1
t_finall_s = 1.0

[[fmu]]
name = "stair"
path = "stair.fmu"
start_values = { period = "slow", perod = 1.0 }

[[block]]
name = "ref"
type = "referense"

[wiring]
connections = ["stair.counter -> nowhere.u"]
""")
    assert main(["simulate", str(toml)]) == 2
    err = capsys.readouterr().err
    assert "unknown key 't_finall_s' (did you mean 't_final_s'?)" in err
    assert "missing 't_final_s'" in err
    assert "start value period = 'slow'" in err and "'perod' is unknown (did you mean 'period'?)" in err
    assert "unknown block type 'referense' (did you mean 'reference'?)" in err


@pytest.mark.parametrize("engine", ["python", "c"])
def test_a_bound_exceeded_before_the_termination_is_unstable(cf, engine):
    plant = FMUBlock(cf[("terminate", 3)], start_values={"t_stop": 0.5}, outputs=["x"])
    sim = Simulation([plant], [], dt_s=0.1, divergence_bounds={"plant.x": 0.25})
    r = sim.run(t_final_s=1.0, engine=engine)
    assert r.status == "unstable" and r.message.startswith("unstable at t = 0.3 s: plant.x = 0.3")
    assert r.time_s[-1] == pytest.approx(0.3, abs=1e-12)


@pytest.mark.parametrize("version", [2, 3])
def test_zeno_bouncing_ball_stops_the_run_instead_of_falling_through(cf, version, monkeypatch):
    # without a rest speed the bounces accumulate at t* = t1 + 2 e v1 / (g (1 - e)) (Zeno): the master must
    # neither miss a bounce (the ball would fall through the floor with status ok) nor loop forever
    from labsuite.cosim import fmu_block

    monkeypatch.setattr(fmu_block, "MAX_EVENTS_PER_STEP", 50)  # the guard's value only changes the run time
    plant = FMUBlock(cf[("bouncing", version)], interface="me", start_values={"v_min": 0.0, "e": 0.5})
    with pytest.raises(SimulationError, match="more than 50 events in the step .* Zeno") as info:
        Simulation([plant], [], dt_s=0.01).run(t_final_s=2.0)
    g, e = 9.81, 0.5
    t1 = math.sqrt(2.0 / g)
    t_zeno = t1 + 2 * e * g * t1 / (g * (1 - e))
    assert info.value.time_s == pytest.approx(t_zeno, abs=0.01)  # within the master step of the Zeno point
    assert np.all(info.value.partial["plant.h"] >= -1e-9)  # no fall-through before it
