"""Issue 24, "a newcomer's first hour": what an error message suggests is offered where the
user works (``dv_offset='first'`` on the command line and in scene files)."""

import numpy as np
import pytest

from metacap_sim import SceneError, get_law, load_scene
from metacap_sim.laws.library import data_dir

SHIFTED = "# an FE run that starts at 2 mL\ndV [mL],P [kPa]\n2,0\n3,10\n4,15\n5,12\n6,20\n7,30\n"


@pytest.fixture
def shifted(tmp_path):
    path = tmp_path / "shifted.csv"
    path.write_text(SHIFTED)
    return path


def test_the_cli_takes_the_dv_offset_the_error_suggests(run_cli, shifted):
    code, _, err = run_cli("characterize", str(shifted), "--json")
    assert code == 2 and "--dv-offset first" in err and len(err.strip().splitlines()) == 1
    code, first, err = run_cli("characterize", str(shifted), "--dv-offset", "first", "--json")
    assert code == 0, err
    code, by_volume, err = run_cli("characterize", str(shifted), "--dv-offset", "2mL", "--json")
    assert code == 0, err
    assert first == by_volume
    law = get_law(str(shifted), dv_offset="first")
    assert law.dv_max == pytest.approx(5e-6)
    assert law.pressure(2e-6) == pytest.approx(15e3)  # the table's point, exact (6 rows)
    code, _, err = run_cli("characterize", str(shifted), "--dv-offset", "abc")
    assert code == 2 and "--dv-offset" in err


def test_a_scene_file_takes_dv_offset(tmp_path, shifted):
    text = (data_dir() / "scenes" / "gripper_10mL.toml").read_text()
    law = get_law("metacap_fig1")
    dv = np.linspace(0.0, law.dv_max, 200)
    rows = "\n".join(f"{(x + 3e-6) * 1e6:.12g},{law.pressure(x) / 1e3:.12g}" for x in dv)
    (tmp_path / "fe_run.csv").write_text("# metacap_fig1 shifted by 3 mL\ndV [mL],P [kPa]\n"
                                         + rows + "\n")
    scene_text = text.replace('law = "metacap_fig1"', 'law = "fe_run.csv"\ndv_offset = "first"')
    assert scene_text != text
    (tmp_path / "scene.toml").write_text(scene_text)
    scene = load_scene(tmp_path / "scene.toml")
    assert scene.cap.law.dv_max == pytest.approx(law.dv_max, rel=1e-12)
    assert scene.cap.law.pressure(5e-6) == pytest.approx(float(law.pressure(5e-6)), rel=1e-3)
    (tmp_path / "bad.toml").write_text(text.replace('law = "metacap_fig1"',
                                                    'law = "metacap_fig1"\ndv_offset = "x"'))
    with pytest.raises(SceneError, match="dv_offset"):
        load_scene(tmp_path / "bad.toml")


def test_every_scene_key_says_what_it_means():
    """The scene-file reference is generated from SCHEMA and MEANINGS: every key of every
    component type has a meaning, and no meaning names a key the reader does not take."""
    from metacap_sim.network.scene import MEANINGS, SCHEMA

    assert set(MEANINGS) == set(SCHEMA)
    for ctype, schema in SCHEMA.items():
        assert set(MEANINGS[ctype]) == set(schema), ctype
        assert all(len(text) > 15 for text in MEANINGS[ctype].values()), ctype
    assert "standard volume" in MEANINGS["mass_flow"]["rate"]


TWO_CHAMBERS = """
name = "two_chambers"
t1 = "0.5 s"
[components.a]
type = "chamber"
volume = "10 mL"
pressure = "20 kPa"
[components.b]
type = "chamber"
volume = "5 mL"
[components.pipe]
type = "tube"
length = "100 mm"
diameter = "0.5 mm"
[[connections]]
from = "a"
to = "b"
via = "pipe"
"""


def test_a_cli_run_with_output_times_keeps_its_program_on_disk(tmp_path):
    """``--times`` on a network: the solve with output times is kept on disk (jax.export),
    so the next process loads it instead of tracing and compiling again (it used to hold a
    host callback, which cannot be serialised): a fresh cache folder holds a segment program
    after one run, and a second run with other times of the same count uses it."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    scene = tmp_path / "two.toml"
    scene.write_text(TWO_CHAMBERS)
    cli = str(Path(sys.executable).parent / "metacap-sim")
    env = {**os.environ, "METACAP_SIM_CACHE_DIR": str(tmp_path / "cache")}
    env.pop("EQX_ON_ERROR", None)
    runs = []
    for times in ("0.1,0.2,0.3", "0.15,0.25,0.35"):
        proc = subprocess.run([cli, "simulate", str(scene), "--times", times, "--json"],
                              capture_output=True, text=True, env=env)
        assert proc.returncode == 0, proc.stderr
        runs.append(json.loads(proc.stdout))
    assert list((tmp_path / "cache" / "export").glob("segment-*.bin"))
    assert runs[1]["series"]["t_s"] == pytest.approx([0.15, 0.25, 0.35])
    assert runs[0]["final"] == runs[1]["final"]  # the state at t1 does not depend on them
