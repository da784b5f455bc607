"""`metacap-sim cap --model 3d --no-stability`: the 3-D level's path without the count of
the tangent's negative eigenvalues, and its one-line refusal on the other levels."""

import json

import pytest

import metacap_sim.laws.cap_3d as cap_3d


def test_no_stability_reaches_the_3d_level(monkeypatch, run_cli):
    """The flag traces the path with stability=False: no counts, no bifurcation, and the
    path still obeys dU = P dV (its stored energy is the work of the pressure)."""
    monkeypatch.setenv("METACAP_SIM_CACHE_DIR", "off")
    seen, solve = [], cap_3d.solve_cap_3d

    def traced(*args, **kwargs):
        seen.append(solve(*args, **kwargs))
        return seen[-1]

    monkeypatch.setattr(cap_3d, "solve_cap_3d", traced)
    code, out, err = run_cli("cap", "--model", "3d", "--plain", "--elements", "8",
                             "--dv-max", "1mL", "--no-stability", "--json")
    assert code == 0, err
    (path,) = seen
    assert path.negative == {} and path.bifurcations == []
    assert json.loads(out)["mesh"]["steps"] == path.steps > 5
    work = (0.5 * (path.p[1:] + path.p[:-1]) * (path.dv[1:] - path.dv[:-1])).sum()
    assert work == pytest.approx(path.energy[-1], rel=1e-2)


@pytest.mark.parametrize("argv", [["--model", "shell"], ["--model", "3d", "--load", "apex"]])
def test_no_stability_needs_the_3d_level_under_volume_control(argv, run_cli):
    code, _, err = run_cli("cap", "--plain", "--no-stability", *argv)
    assert code == 2 and "--no-stability needs --model 3d" in err
    assert len(err.strip().splitlines()) == 1
