"""The README's examples work as written: its complete scene files simulate, its ``metacap-sim``
command lines exit 0 (those that run for long are skipped, each with its reason), its Python
block runs, and the numbers it states hold."""

import re
import shlex
from pathlib import Path

import numpy as np
import pytest

from metacap_sim import get_law, load_scene, simulate
from metacap_sim.laws.family import write_constructed_family

ROOT = Path(__file__).resolve().parent.parent
README = (ROOT / "README.md").read_text(encoding="utf-8")

# The start of a command line, and why it is not run here.
SLOW = {
    "simulate data/scenes/gripper_10mL.toml --model inertial":
        "compiles the inertial model with JAX (tens of seconds on a first run)",
    "simulate swimmer_channel": "compiles a network with JAX (30-50 s on a first run)",
    "simulate untethered": "compiles a network with JAX (30-50 s on a first run)",
    "landscape my_caps/ --measure frequency_hz": "starts a local Dask cluster",
    "fit valve": "a least-squares fit of the valve scene, 10-20 s (tests/test_fit.py fits it)",
}
# The paper's energies at 10 and 90 mL [mJ]: dE_air, dE_cap, dE; the README says that the
# shipped metacap_fig1 gives them within 0.06 %.
PAPER_MJ = {10: (97.6, 19.3, 116.9), 90: (370.2, -10.3, 359.9)}


def _blocks(language):
    return re.findall(rf"```{language}\n(.*?)```", README, re.S)


def _commands():
    """The arguments after ``metacap-sim`` of every README bash line that runs it."""
    commands = []
    for block in _blocks("bash"):
        for line in block.replace("\\\n", " ").splitlines():
            _, found, arguments = line.partition("metacap-sim ")
            if found:
                commands.append(shlex.split(arguments, comments=True))
    return commands


def _is_scene(text):
    """A TOML block is a whole scene when every component its connections name is in it."""
    import tomllib

    doc = tomllib.loads(text)
    names = set(doc.get("components", {})) | {"ambient"}
    ends = {c.get(k) for c in doc.get("connections", []) for k in ("from", "to", "via")}
    return bool(doc.get("components")) and ends - {None} <= names


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    """A folder like a user's: the repository's ``data/``, a P-V table of their own
    (``my_fe_run.csv``) and a family of laws (``my_caps/``)."""
    (tmp_path / "data").symlink_to(ROOT / "data")
    law = get_law("metacap_fig1")
    dv = np.linspace(0.0, law.dv_max, 200)
    np.savetxt(tmp_path / "my_fe_run.csv", np.column_stack([dv * 1e6, law.pressure(dv) / 1e3]),
               delimiter=",", header="dV_mL,P_kPa", comments="")
    write_constructed_family(tmp_path / "my_caps", [3e-3, 5e-3], [4e-3, 6e-3])
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_the_readme_has_examples():
    assert len(_commands()) >= 15 and _blocks("python") and any(map(_is_scene, _blocks("toml")))


@pytest.mark.parametrize("text", [b for b in _blocks("toml") if _is_scene(b)])
def test_scene_blocks_simulate(text, tmp_path):
    (tmp_path / "scene.toml").write_text(text, encoding="utf-8")
    result = simulate(load_scene(tmp_path / "scene.toml"))
    assert [e["kind"] for e in result.events] == ["snap"]


@pytest.mark.parametrize("argv", _commands(), ids=shlex.join)
def test_command_lines_run(argv, workdir, run_cli):
    line = shlex.join(argv)
    for start, reason in SLOW.items():
        if line.startswith(start):
            pytest.skip(reason)
    code, out, err = run_cli(*argv)
    assert code == 0, err
    if argv[:4] == ["energy", "--v0", "10,90", "--onset"]:  # the paper's energies
        rows = [line.split() for line in out.splitlines()[2:]]
        for row in rows:
            ours = [float(x) for x in row[5:8]]
            for value, paper in zip(ours, PAPER_MJ[round(float(row[0]))]):
                assert abs(value - paper) <= 6e-4 * abs(paper) + 0.005  # 0.01 mJ printed
        assert len(rows) == 2


def test_python_block_runs():
    for block in _blocks("python"):
        exec(compile(block, "README.md", "exec"), {})
