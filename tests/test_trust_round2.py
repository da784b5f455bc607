"""Issue 23, "trust, round 2" (the simulate, cap and Python API items): a source's time table
is never replaced by an output, output grids and step budgets beyond a stated limit are
refused before any work, one check of output times for every level, bounded cap options, a
MetacapError naming the argument for wrong Python values, and the README's
``table = "flow.csv"``. Nothing here compiles a JAX solve: every refusal comes first."""

import contextlib
import io
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from metacap_sim.cli import main
from metacap_sim.errors import InputTypeError, MetacapError, SceneError
from metacap_sim.physics.gas import make_gas
from metacap_sim.inputs import MAX_POINTS, NETWORK_POINTS
from metacap_sim.levels.quasistatic import simulate_quasistatic
from metacap_sim.network.scene_file import load_scene
from metacap_sim.laws.shell_geometry import CapGeometry, Gent, MooneyRivlin, NeoHookean
from metacap_sim.solve.simulation import simulate
from metacap_sim.physics.waveform import TableWaveform, Waveform

FLOW = "time [s],factor\n0,0\n0.5,1\n2,1\n"
SCENE = """name = "fed"
t1 = "1 s"
[components.pump]
type = "pump"
free_flow = "1.5 L/min"
stall_pressure = "70 kPa"
{source}
[components.chamber]
type = "chamber"
volume = "10 mL"
[components.cap]
type = "cap"
law = "metacap_fig1"
[[connections]]
from = "pump"
to = "chamber"
[[connections]]
from = "cap"
to = "chamber"
"""
FORMS = {"inline": 'waveform = { table = "flow.csv" }', "documented": 'table = "flow.csv"'}


def one_line_error(code, err):
    return code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def cli(*argv):
    """(exit code, stdout, stderr) of ``metacap-sim argv`` run in this process."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main([str(a) for a in argv])
            code = 0
        except SystemExit as stop:
            code = stop.code
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(params=list(FORMS))
def fed_scene(request, tmp_path):
    """A scene whose pump follows the time table 'flow.csv' beside it (both spellings)."""
    (tmp_path / "flow.csv").write_text(FLOW)
    path = tmp_path / "scene.toml"
    path.write_text(SCENE.format(source=FORMS[request.param]))
    return path


# ------------------------------------------------------------ a source's table is an input
def test_simulate_refuses_to_write_over_the_waveform_table(fed_scene):
    table = fed_scene.with_name("flow.csv")
    before = table.read_bytes()
    code, _, err = cli("simulate", fed_scene, "-o", table)
    assert one_line_error(code, err) and "is the input file" in err and "--output" in err
    assert table.read_bytes() == before


def test_the_documented_table_form_loads_beside_the_scene(fed_scene, tmp_path_factory,
                                                          monkeypatch):
    monkeypatch.chdir(tmp_path_factory.mktemp("elsewhere"))  # not the scene's folder
    net = load_scene(str(fed_scene))
    (feed,) = net.sources
    wave = feed.device.waveform
    assert isinstance(wave, TableWaveform) and wave.kind == "factor"
    assert np.array_equal(wave.times, [0.0, 0.5, 2.0])
    assert np.array_equal(wave.values, [0.0, 1.0, 1.0])


def test_a_scene_dict_reads_its_table_from_the_current_directory(tmp_path, monkeypatch):
    """``scene_from_dict`` has no scene folder: a relative ``table`` is read from the current
    directory, and a missing one is one SceneError (the property test found a TypeError)."""
    import tomllib

    from metacap_sim.network.scene_file import scene_from_dict

    doc = tomllib.loads(SCENE.format(source='table = "flow.csv"'))
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SceneError, match="no such file"):
        scene_from_dict(doc)
    (tmp_path / "flow.csv").write_text(FLOW)
    (feed,) = scene_from_dict(doc).sources
    assert np.array_equal(feed.device.waveform.values, [0.0, 1.0, 1.0])


@pytest.mark.parametrize("source, words", [
    ('table = "missing.csv"', ["[components.pump] table 'missing.csv'", "no such file",
                               "tried"]),
    ("table = 5", ["[components.pump] table", "expected text"]),
    ('table = "flow.csv"\nwaveform = { shape = "step" }', ["'waveform' or 'table'"]),
])
def test_the_documented_table_form_is_validated(tmp_path, source, words):
    (tmp_path / "flow.csv").write_text(FLOW)
    (tmp_path / "scene.toml").write_text(SCENE.format(source=source))
    with pytest.raises(SceneError) as err:
        load_scene(str(tmp_path / "scene.toml"))
    assert "\n" not in str(err.value)
    for word in words:
        assert word in str(err.value)


# ------------------------------------------------------------ output grids within a limit
@pytest.mark.parametrize("argv, words", [
    (["gripper_90mL", "--dt", "1e-9"], ["--dt", "5,000,000,001", "1,000,000", "5e-06 s"]),
    (["swimmer_channel", "--dt", "1us"], ["--dt", "50,000 on the network engine"]),
    (["gripper_90mL", "--max-steps", str(10 * MAX_POINTS)], ["--max-steps", "1000000"]),
])
def test_grids_beyond_the_limit_are_refused_before_any_work(argv, words):
    code, out, err = cli("simulate", *argv)
    assert one_line_error(code, err) and not out
    for word in words:
        assert word in err


def test_the_limits_are_stated_in_the_help():
    code, out, _ = cli("simulate", "--help")
    assert code == 0
    text = " ".join(out.split())
    assert f"{MAX_POINTS:,} output times ({NETWORK_POINTS:,} on the network engine)" in text
    assert "strictly increasing" in text and "1<=x<=1000000" in text


def test_a_waveform_of_a_nanosecond_period_is_refused(tmp_path):
    (tmp_path / "scene.toml").write_text(SCENE.format(
        source='waveform = { shape = "square", period = 1e-9 }'))
    code, _, err = cli("simulate", tmp_path / "scene.toml")
    assert one_line_error(code, err)
    assert "waveform period = 1e-09 s" in err and "250,000" in err and "period >= 4e-06 s" in err
    with pytest.raises(SceneError, match="250,000"):
        Waveform("square", period=1e-9).jump_times(1.0)
    edges = Waveform("square", period=4e-6).jump_times(1.0)  # the limit: 2 distinct edges
    assert abs(edges.size - 2 * 250_000) <= 2  # a period (rise = 0)


@pytest.mark.parametrize("argv, longest", [([], 2160.0), (["--dt", "10"], 8.317e4)])
def test_a_periodic_scene_tiled_beyond_the_limit_is_refused(argv, longest):
    """The valve's 1 s cycle repeated to 1e6 s: 4.6 GB and minutes before; now one line with
    the longest t1 within the limit."""
    code, out, err = cli("simulate", "valve", "--t1", "1e6s", *argv)
    assert one_line_error(code, err) and not out
    assert "repeats the 0.998 s cycle" in err and "1,000,000" in err
    assert float(err.split("use t1 <= ")[1].split(" s")[0]) == pytest.approx(longest, rel=1e-3)


def test_the_python_api_refuses_the_same_grids():
    scene, net = load_scene("gripper_90mL"), load_scene("swimmer_channel")
    with pytest.raises(SceneError, match="2,000,000 output times, more than the limit of "
                                         "1,000,000"):
        simulate(scene, save_at=np.linspace(0.0, 1.0, 2 * MAX_POINTS))
    with pytest.raises(SceneError, match="more than the limit of 50,000"):
        simulate(net, save_at=np.linspace(0.0, 1.0, NETWORK_POINTS + 1))
    with pytest.raises(SceneError, match="max_steps = 1e\\+07: more than the limit"):
        simulate(scene, model="hybrid", max_steps=1e7)
    with pytest.raises(SceneError, match="max_steps = 60000: more than the limit of 50,000 "
                                         "steps on the network engine"):
        simulate(net, max_steps=60_000)


@pytest.mark.parametrize("name, t1, words", [
    ("gripper_90mL", 1000.0, ["2,004,096 steps", "limit of 1,000,000;", "t1 <= 498 s"]),
    ("swimmer_channel", 30.0, ["64,096 steps", "50,000 on the network engine", "t1 <= 22.95 s"]),
])
def test_the_inertial_default_budget_of_a_long_horizon_is_refused(name, t1, words):
    """The inertial level budgets 4096 + 2000 steps a second and holds them all: a horizon
    of 1000 s would allocate 2e6 steps (1e6 s: 2e9, out of memory)."""
    with pytest.raises(SceneError) as err:
        simulate(load_scene(name), t1, model="inertial")
    for word in words:
        assert word in str(err.value)


# ------------------------------------------------------------ one check of output times
LEVELS = ["quasistatic", "hybrid", "inertial"]


@pytest.mark.parametrize("times, index, before", [("0.5,0.1", 1, 0.5), ("0.5,0.5", 1, 0.5)])
def test_every_level_refuses_times_that_do_not_increase(times, index, before):
    messages = set()
    for level in LEVELS:
        code, _, err = cli("simulate", "gripper_90mL", "--model", level, "--times", times)
        assert one_line_error(code, err)
        messages.add(err)
    code, _, err = cli("simulate", "swimmer_channel", "--times", times)
    messages.add(err.replace("[0, 3] s", "[0, 5] s"))  # the network scene's t1 is 3 s
    (message,) = messages
    assert f"--times[{index}] = {times.split(',')[1]} s is not after --times[0] = {before:g} s" \
        in message and "strictly increasing" in message


@pytest.mark.parametrize("save_at", [[0.5, 0.1], [0.5, 0.5]])
def test_every_level_of_the_api_gives_the_same_message(save_at):
    scene, net = load_scene("gripper_90mL"), load_scene("swimmer_channel")
    calls = [lambda m=m: simulate(scene, 1.0, model=m, save_at=save_at) for m in LEVELS]
    calls += [lambda: simulate(net, 1.0, save_at=save_at),
              lambda: simulate_quasistatic(scene, 1.0, save_at=save_at)]
    messages = set()
    for call in calls:
        with pytest.raises(SceneError) as err:
            call()
        messages.add(str(err.value))
    assert messages == {f"save_at[1] = {save_at[1]:g} s is not after save_at[0] = 0.5 s: "
                        "output times must be strictly increasing, inside [0, 1] s (0 to t1)"}


def test_a_dt_grid_ends_at_t1_and_increases():
    from metacap_sim.cli.simulate import _output_times

    # numpy's arange(0, 1.1, 0.1) ends at 1.1000000000000001, above t1
    grid = _output_times(0.1, None, 1.1, MAX_POINTS)
    assert grid.size == 12 and grid[-1] == 1.1 and np.all(np.diff(grid) > 0)
    assert _output_times(0.25, None, 1.0, MAX_POINTS).tolist() == [0, 0.25, 0.5, 0.75, 1.0]


# ------------------------------------------------------------ cap options bounded
@pytest.mark.parametrize("argv, words", [
    (["--radius", "1e300m"], ["--radius", "(0, 100 m]"]),
    (["--elements", "20000"], ["--elements 20000", "8 to 480"]),
    (["--model", "solid", "--elements", "500"], ["8 to 120"]),
    (["--model", "solid", "--modes", "100000"], ["--modes", "2<=x<=24"]),
    (["--angle", "0.01deg", "--plain"], ["2.4 x the cap volume", "1e-15", "--angle >="]),
    (["--plain", "--dv-max", "1e9L"], ["--dv-max", "1e-15 to 1000 m^3"]),
])
def test_cap_options_out_of_range_are_refused_in_one_line(argv, words):
    code, out, err = cli("cap", *argv)
    assert one_line_error(code, err) and not out
    for word in words:
        assert word in err


def test_cap_help_states_the_ranges():
    code, out, _ = cli("cap", "--help")
    text = " ".join(out.split())
    assert code == 0
    assert "default 120, at most 480" in text and "default 30, at most 120" in text
    assert "2<=x<=24" in text


def test_the_smallest_suggested_angle_gives_a_law():
    """The angle the refusal suggests is one a P-V law can hold (2.4 V >= 1e-15 m^3)."""
    code, _, err = cli("cap", "--angle", "0.01deg", "--plain")
    suggested = float(err.split("--angle >= ")[1].split(" deg")[0])
    cap = CapGeometry.plain(0.030, suggested * 1.001 * math.pi / 180, 2.25e-3)
    assert 2.4 * cap.cap_volume >= 1e-15
    assert 2.4 * CapGeometry.plain(0.030, suggested * 0.99 * math.pi / 180,
                                   2.25e-3).cap_volume < 1e-15


def test_the_geometry_refuses_an_overflowing_radius():
    with pytest.raises(MetacapError, match=r"radius = 1e\+303 mm: must be in \(0, 100 m\]"):
        CapGeometry.plain(1e300)


# ------------------------------------------------------------ Python API: MetacapError
@pytest.mark.parametrize("call, kind, words", [
    (lambda: make_gas("polytropic", n="abc"), InputTypeError, ["polytropic index n", "string"]),
    (lambda: make_gas("polytropic", n=0.5), SceneError, ["n = 0.5", ">= 1"]),
    (lambda: make_gas("vdw"), SceneError, ["unknown gas model 'vdw'"]),
    (lambda: make_gas(["real"]), SceneError, ["unknown gas model ['real']"]),
    (lambda: make_gas("real", fluid=3), InputTypeError, ["fluid = 3"]),
    (lambda: NeoHookean("abc"), InputTypeError, ["shear_modulus = 'abc'", "Pa"]),
    (lambda: MooneyRivlin(0.36e6, ratio="0.2"), InputTypeError, ["ratio"]),
    (lambda: Gent(jm=[1, 2]), InputTypeError, ["jm", "one number"]),
    (lambda: load_scene("swimmer_channel").with_parameter(5, 1e-3), InputTypeError,
     ["parameter path = 5", "expected str"]),
    (lambda: load_scene("swimmer_channel").with_parameter("channel.diameter", "abc"),
     InputTypeError, ["diameter", "string"]),
])
def test_wrong_python_arguments_raise_a_metacap_error_naming_them(call, kind, words):
    with pytest.raises(kind) as err:
        call()
    assert isinstance(err.value, MetacapError) and "\n" not in str(err.value)
    for word in words:
        assert word in str(err.value)


# ------------------------------------------------------------ property: random cap options
GOOD = {"--radius": ["30mm", "25 mm"], "--angle": ["57.85deg", "1rad"],
        "--thickness": ["2.25mm", "3mm"], "--elements": ["8", "10"]}
BAD = st.one_of(st.sampled_from(["", "abc", "-1", "0", "nan", "inf", "1e300", "-1e-300",
                                 "1e300m", "0.01deg", "90000", "1e-9m", "10 kPa", "2,3"]),
                st.text(max_size=6), st.floats(allow_nan=True).map(repr),
                st.integers(-10**6, 10**6).map(str))
OPTIONS = ["--radius", "--angle", "--thickness", "--ring-thickness", "--ring-start",
           "--ring-angle", "--ribs", "--rib-thickness", "--rib-angle", "--rib-width",
           "--material", "--shear-modulus", "--mooney-ratio", "--gent-jm", "--youngs-modulus",
           "--poisson", "--rib-model", "--elements", "--dv-max", "--modes"]  # shell only


@st.composite
def cap_argv(draw):
    """``cap --plain --elements 8`` (a solve of seconds) with one to three options of random,
    mostly bad, values."""
    argv = ["--plain", "--elements", "8", "--dv-max", "2mL"]
    for option in draw(st.lists(st.sampled_from(OPTIONS), min_size=1, max_size=3,
                                unique=True)):
        value = draw(st.one_of(st.sampled_from(GOOD.get(option, ["1"])), BAD))
        if option in ("--elements", "--dv-max"):
            i = argv.index(option)
            argv[i:i + 2] = []
        argv += [option, value]
    return argv


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(argv=cap_argv())
@example(argv=["--plain", "--elements", "8", "--radius", "1e300m"])
@example(argv=["--plain", "--elements", "8", "--angle", "0.01deg", "--json"])
@example(argv=["--plain", "--elements", "20000"])
@example(argv=["--plain", "--elements", "8", "--angle", "0\r0"])  # echoed: still one line
def test_random_cap_options_succeed_or_fail_in_one_line(argv):
    code, _, err = cli("cap", *argv)
    assert "Traceback" not in err
    assert code == 0 or one_line_error(code, err), (argv, code, err)
