"""Trust, round 2 (issue 23), the landscape part: nothing the user owns is deleted, a killed
run resumes, damaged or foreign stores and bad family files end in one line (exit 2), large
grids are counted and refused unless asked, and random family files and axis strings never
end in a traceback."""

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from metacap_sim.errors import MetacapWarning, SceneError
from metacap_sim.laws.family import constructed_law, write_constructed_family
from metacap_sim.apps.landscape import MAX_POINTS, landscape, open_landscape, parse_axis

pytest.importorskip("zarr", reason="landscapes need xarray and zarr (pip install xarray zarr)")

MM = 1e-3
TC, TR = np.array([2.0, 8.0]) * MM, np.array([3.0, 6.0, 9.0]) * MM  # 6 laws, both classes
V0 = "10mL:200mL:3"
V0_SI = parse_axis(V0, "volume", "mL", "--v0")  # the volumes of the CLI, to the last bit
MEASURES = "class,de_total_j"


@pytest.fixture
def fam(tmp_path):
    write_constructed_family(tmp_path / "family", TC, TR)
    return tmp_path / "family"


@pytest.fixture(scope="module")
def pristine(tmp_path_factory):
    """A store of ours (6 laws x 3 V0) and its family, built once; copy it before harming it."""
    root = tmp_path_factory.mktemp("pristine")
    write_constructed_family(root / "family", TC, TR)
    landscape(root / "family", MEASURES, v0=V0_SI,
              store=root / "r.zarr")
    return root


def snapshot(folder):
    """Every file under ``folder`` (relative path -> bytes)."""
    folder = Path(folder)
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def refused(code, err, *words):
    """Exit 2 with one line on stderr that holds every word."""
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert lines[0].startswith("metacap-sim: error: ")
    for w in words:
        assert w in lines[0], lines[0]
    return lines[0]


# --------------------------------------------------------------------- data never destroyed

def user_folder(path):
    """A folder of the user's own files, with a .zarr name."""
    (path / "deep").mkdir(parents=True)
    (path / "notes.txt").write_text("my notes\n")
    (path / "deep" / "raw.bin").write_bytes(bytes(range(256)))
    return snapshot(path)


@pytest.mark.parametrize("extra", [[], ["--overwrite"]])
def test_a_folder_of_user_files_is_never_replaced(fam, tmp_path, run_cli, extra):
    target = tmp_path / "existing_folder.zarr"
    before = user_folder(target)
    code, _, err = run_cli("landscape", str(fam), "--measure", "class", "-o", str(target),
                           *extra)
    refused(code, err, "existing_folder.zarr", "not a landscape store", "choose another -o")
    assert snapshot(target) == before


@pytest.mark.parametrize("extra", [[], ["--overwrite"]])
def test_the_family_folder_as_the_output_is_refused(tmp_path, run_cli, extra):
    caps = tmp_path / "out" / "caps.zarr"
    write_constructed_family(caps, TC, TR)
    before = snapshot(tmp_path)
    code, _, err = run_cli("landscape", str(caps), "--measure", "class", "-o", str(caps),
                           *extra)
    refused(code, err, "caps.zarr", "input")
    assert snapshot(tmp_path) == before


def test_a_store_that_holds_the_family_is_refused(tmp_path, run_cli):
    write_constructed_family(tmp_path / "all.zarr" / "caps", TC, TR)
    before = snapshot(tmp_path)
    code, _, err = run_cli("landscape", str(tmp_path / "all.zarr" / "caps"), "--measure",
                           "class", "-o", str(tmp_path / "all.zarr"), "--overwrite")
    refused(code, err, "all.zarr", "holds the input")
    assert snapshot(tmp_path) == before


def test_a_store_of_ours_with_a_user_file_in_it_is_kept(pristine, tmp_path, run_cli):
    store = tmp_path / "r.zarr"
    shutil.copytree(pristine / "r.zarr", store)
    (store / "README.txt").write_text("keep me")
    before = snapshot(store)
    for extra in ([], ["--overwrite"]):
        code, _, err = run_cli("landscape", str(pristine / "family"), "--measure", MEASURES,
                               "--v0", V0, "-o", str(store), *extra)
        refused(code, err, "README.txt", "r.zarr")
        assert snapshot(store) == before


def test_a_store_of_ours_resumes_and_is_replaced_only_with_overwrite(pristine, tmp_path,
                                                                     run_cli):
    store = tmp_path / "r.zarr"
    shutil.copytree(pristine / "r.zarr", store)
    args = ["landscape", str(pristine / "family"), "--measure", MEASURES, "--v0", V0, "-o",
            str(store), "--json"]
    code, out, err = run_cli(*args)
    assert code == 0, err
    assert (json.loads(out)["computed"], json.loads(out)["reused"]) == (0, 18)
    code, out, err = run_cli(*args, "--overwrite")
    assert code == 0, err
    assert (json.loads(out)["computed"], json.loads(out)["reused"]) == (18, 0)


# ------------------------------------------------------------------------- a killed run

CHILD = textwrap.dedent("""
    import io, sys, time
    import numpy as np
    from metacap_sim.apps.landscape import landscape, parse_axis

    real, calls = np.savez, []

    def savez(handle, **arrays):
        # the third journal batch: half its bytes reach the disk, then the run is killed
        calls.append(1)
        if len(calls) < 3:
            return real(handle, **arrays)
        buf = io.BytesIO()
        real(buf, **arrays)
        handle.write(buf.getvalue()[:len(buf.getvalue()) // 2])
        handle.flush()
        time.sleep(600)

    np.savez = savez
    landscape(sys.argv[1], "class,de_total_j", v0=parse_axis(sys.argv[3], "volume", "mL", "v0"),
              store=sys.argv[2])
""")


def test_a_run_killed_mid_batch_loses_only_that_batch(fam, tmp_path, run_cli):
    store = tmp_path / "k.zarr"
    journal = store / "_journal"
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(fam), str(store), V0],
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    partial = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and child.poll() is None:
            whole = list(journal.glob("[!.]*.npz")) if journal.is_dir() else []
            partial = list(journal.glob(".*.npz")) if journal.is_dir() else []
            if len(whole) == 2 and partial and partial[0].stat().st_size > 0:
                break  # the child hangs in its third batch, half of it on the disk
            time.sleep(0.05)
        assert child.poll() is None, child.stderr.read().decode()
        assert partial, "the child never wrote its third batch"
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    assert child.returncode == -signal.SIGKILL
    assert len(list(journal.glob("[!.]*.npz"))) == 2  # two whole batches
    with pytest.raises(zipfile.BadZipFile):  # the kill left a torn file
        zipfile.ZipFile(partial[0])
    code, out, err = run_cli("landscape", str(fam), "--measure", MEASURES, "--v0", V0, "-o",
                             str(store), "--json")
    assert code == 0, err
    data = json.loads(out)
    assert (data["computed"], data["reused"]) == (4 * 3, 2 * 3)
    fresh = landscape(fam, MEASURES, v0=V0_SI)
    assert np.array_equal(open_landscape(store)["de_total_j"].values,
                          fresh["de_total_j"].values, equal_nan=True)
    assert not journal.exists()


def test_a_torn_journal_file_under_its_final_name_is_computed_again(fam, tmp_path):
    store = tmp_path / "k.zarr"

    def stop(done, total):
        if done >= 2 * 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        landscape(fam, MEASURES, v0=V0_SI, store=store, callback=stop)
    first, second = sorted((store / "_journal").glob("*.npz"))
    second.write_bytes(second.read_bytes()[:100])  # as a crash of the file system leaves it
    (store / "_journal" / f".{first.name}").write_bytes(first.read_bytes()[:50])
    ds = landscape(fam, MEASURES, v0=V0_SI, store=store)
    assert (ds.attrs["computed"], ds.attrs["reused"]) == (5 * 3, 3)
    assert int(ds["done"].sum()) == 18


# ------------------------------------------------------------------- damaged or foreign

def test_a_missing_chunk_is_computed_again_never_reported_as_nan(pristine, tmp_path,
                                                                run_cli):
    store = tmp_path / "r.zarr"
    shutil.copytree(pristine / "r.zarr", store)
    full = open_landscape(store)
    (store / "de_total_j" / "0.0.0").unlink()
    with pytest.raises(SceneError, match=r"r.zarr.*de_total_j/0.0.0 missing"):
        open_landscape(store)
    code, out, err = run_cli("landscape", str(pristine / "family"), "--measure", MEASURES,
                             "--v0", V0, "-o", str(store), "--json")
    assert code == 0
    assert "de_total_j/0.0.0" in err and len(err.strip().splitlines()) == 1  # a warning
    data = json.loads(out)
    assert (data["computed"], data["reused"]) == (18, 0)
    assert np.array_equal(open_landscape(store)["de_total_j"].values,
                          full["de_total_j"].values, equal_nan=True)
    (store / "done" / "0.0.0").unlink()
    with pytest.warns(MetacapWarning, match="done/0.0.0.*their 18 points"):
        ds = landscape(pristine / "family", MEASURES, v0=V0_SI, store=store)
    assert ds.attrs["computed"] == 18


def _foreign(store, version):
    import zarr

    group = zarr.open_group(store, mode="w", zarr_format=version)
    group.create_array("x", data=np.arange(5.0))
    group.attrs["title"] = "another program"


DAMAGE = {
    "zmetadata missing": lambda s: (s / ".zmetadata").unlink(),
    "zmetadata garbage": lambda s: (s / ".zmetadata").write_bytes(b"\x00garbage{"),
    "garbage chunk": lambda s: (s / "de_total_j" / "0.0.0").write_bytes(os.urandom(64)),
    "truncated zgroup": lambda s: (s / ".zgroup").write_bytes((s / ".zgroup").read_bytes()[:7]),
    "truncated zattrs": lambda s: (s / ".zattrs").write_bytes((s / ".zattrs").read_bytes()[:40]),
    "foreign v2": lambda s: (shutil.rmtree(s), _foreign(s, 2)),
    "foreign v3, zarr.json truncated": lambda s: (
        shutil.rmtree(s), _foreign(s, 3),
        (s / "zarr.json").write_bytes((s / "zarr.json").read_bytes()[:20])),
}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_damaged_or_foreign_stores_get_one_line_and_survive(pristine, tmp_path, run_cli,
                                                            damage):
    store = tmp_path / "r.zarr"
    shutil.copytree(pristine / "r.zarr", store)
    DAMAGE[damage](store)
    before = snapshot(store)
    args = ["landscape", str(pristine / "family"), "--measure", MEASURES, "--v0", V0, "-o",
            str(store)]
    code, _, err = run_cli(*args)
    refused(code, err, "r.zarr", "--overwrite")
    assert snapshot(store) == before
    with pytest.raises(SceneError, match="r.zarr"):
        open_landscape(store)
    code, _, err = run_cli(*args, "--overwrite")
    assert code == 0, err
    assert int(open_landscape(store)["done"].sum()) == 18


# -------------------------------------------------------------------- bad family files

@pytest.mark.parametrize("content, words", [
    ("# t_c: 4 mm\n# t_r: 3 mm\n# note: caf\xe9\ndV_m3,P_Pa\n0,0\n".encode("latin-1"),
     ["odd.csv", "line 3", "UTF-8"]),
    (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe", ["odd.csv", "line 1", "UTF-8"]),
    (b"\x00\x01\x02binary\n", ["odd.csv", "t_c"]),
])
def test_an_unreadable_family_file_is_named(fam, run_cli, content, words):
    (fam / "odd.csv").write_bytes(content)
    code, _, err = run_cli("landscape", str(fam), "--measure", "class")
    refused(code, err, *words)


# ------------------------------------------------------------------- size, options, extras

def test_a_grid_beyond_the_limit_is_refused_before_any_work(fam, tmp_path, run_cli):
    store = tmp_path / "big.zarr"
    code, _, err = run_cli("landscape", str(fam), "--measure", "de_total_j", "--v0",
                           "10:200:1000000", "-o", str(store))
    refused(code, err, "6000000 points", f"limit of {MAX_POINTS}", "--max-points")
    assert not store.exists()
    code, _, err = run_cli("landscape", str(fam), "--measure", "de_total_j", "--v0",
                           "10:200:2000", "--max-points", "11999")
    refused(code, err, "12000 points", "limit of 11999")
    with pytest.raises(SceneError, match="max_points="):
        landscape(fam, "class", max_points=5)


def test_a_large_run_prints_its_count_and_an_estimate(fam, run_cli):
    code, out, err = run_cli("landscape", str(fam), "--measure", "de_total_j", "--v0",
                             "10:200:2000", "--json")
    assert code == 0, err
    assert "computing 12000 points (6 laws x 2000 v0)" in err
    assert "about" in err and "for the other" in err  # the estimate after a batch
    assert json.loads(out)["computed"] == 12000  # stdout stays pure JSON


def test_progress_bar_on_request(fam, capsys):
    landscape(fam, "class", progress=True)
    err = capsys.readouterr().err
    assert "landscape:" in err and "/6 [" in err and "computing" not in err  # small: no count


def test_max_points_is_in_the_help(run_cli):
    code, out, _ = run_cli("landscape", "--help")
    assert code == 0 and str(MAX_POINTS) in out and "--overwrite" in out


@pytest.mark.parametrize("extra", [["--workers", "2"], ["--scheduler", "tcp://127.0.0.1:1"]])
def test_workers_without_dask_name_the_extra(fam, run_cli, monkeypatch, extra):
    monkeypatch.setitem(sys.modules, "distributed", None)  # as on a plain pip install
    code, _, err = run_cli("landscape", str(fam), "--measure", "frequency_hz", "--inflow",
                           "1e-6:1e-5:3", "--chamber", "100", "--orifice-c", "2e-9", *extra)
    refused(code, err, 'pip install "metacap-sim[distributed]"')


@pytest.mark.parametrize("extra, missing", [
    ([], ["--chamber", "--orifice-c"]),
    (["--chamber", "100mL"], ["--orifice-c"]),
    (["--orifice-c", "2e-9"], ["--chamber"]),
])
def test_valve_measures_name_their_missing_options(fam, run_cli, extra, missing):
    code, _, err = run_cli("landscape", str(fam), "--measure", "frequency_hz", "--inflow",
                           "1e-6:1e-5:3", *extra)
    line = refused(code, err, "frequency_hz", *missing)
    assert ("--chamber" in line) == ("--chamber" in missing)


# ---------------------------------------------------------------------- property test

NUMBER = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                   st.integers(-10**9, 10**9).map(str), st.sampled_from(["0", "-1", "1e400"]))
UNIT = st.sampled_from(["", "mm", "m", "mL", "L", "kPa", "deg", "parsec", "µm"])
AXIS = st.one_of(
    st.sampled_from(["10:200:3", "10mL:200mL:4:log", "20,90", "0.05 L", "10:200:0"]),
    st.text(max_size=24),
    st.tuples(NUMBER, UNIT, NUMBER, UNIT, st.one_of(NUMBER, st.integers(-3, 40).map(str)),
              st.sampled_from(["", ":log", ":lin", ":x", ":log:log"]))
    .map(lambda t: f"{t[0]}{t[1]}:{t[2]}{t[3]}:{t[4]}{t[5]}"),
    st.lists(st.tuples(NUMBER, UNIT).map("".join), max_size=4).map(",".join),
)
COORD = st.one_of(st.sampled_from(["2 mm", "5mm", "0.008", "9 mm", "3 mm", "1 mL"]),
                  st.tuples(NUMBER, UNIT).map(" ".join))


@st.composite
def family_file(draw):
    """Bytes of a law file: any bytes, or coordinates (mostly valid) over a table (mostly a
    constructed snap law, sometimes random rows), in UTF-8, latin-1 or UTF-16."""
    if draw(st.integers(0, 4)) == 0:
        return draw(st.binary(max_size=200))
    meta = [f"# {key}: {draw(COORD)}" for key in ("t_c", "t_r") if draw(st.integers(0, 5))]
    meta += [f"# note: {draw(st.text(max_size=10))}"] * draw(st.integers(0, 1))
    if draw(st.booleans()):
        dv, p = constructed_law(draw(st.sampled_from([4, 6])) * MM, 5 * MM)
        rows = ["dV_m3,P_Pa"] + [f"{float(a)!r},{float(b)!r}"
                                 for a, b in zip(dv[::10], p[::10])]
    else:
        rows = [draw(st.sampled_from(["dV_m3,P_Pa", "dV_mL,P_kPa", "x,y", ""]))]
        rows += [f"{draw(NUMBER)},{draw(NUMBER)}" for _ in range(draw(st.integers(0, 6)))]
    text = "\n".join(meta + rows) + "\n"
    return text.encode(draw(st.sampled_from(["utf-8", "utf-8", "latin-1", "utf-16"])),
                       "replace")


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(files=st.lists(family_file(), max_size=2), v0=AXIS,
       with_v0=st.booleans())
def test_random_family_files_and_axes_never_end_in_a_traceback(run_cli, files, v0, with_v0):
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "family"
        write_constructed_family(folder, [2 * MM], [3 * MM, 9 * MM])
        for k, content in enumerate(files):
            (folder / f"random{k}.csv").write_bytes(content)
        args = ["landscape", str(folder), "--measure",
                "class,de_total_j" if with_v0 else "class,peak_p_pa", "--max-points", "400",
                "-o", str(Path(tmp) / "r.zarr"), "--json"]
        if with_v0:
            args += ["--v0", v0]
        code, out, err = run_cli(*args)
    if code == 0:
        json.loads(out)
    else:
        lines = [line for line in err.strip().splitlines()
                 if not line.startswith("metacap-sim: warning: ")]
        assert code == 2 and len(lines) == 1 and lines[0].startswith("metacap-sim: error: "), \
            err
