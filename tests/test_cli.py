"""The command line as a user meets it: strict JSON out, one line of error for bad input."""

from __future__ import annotations

import json
import sys

import pytest

from dip_swingup.cli import main


def _strict_load(path):
    def refuse(constant):
        raise ValueError(f"not JSON: {constant}")

    return json.loads(path.read_text(), parse_constant=refuse)


def test_a_failed_track_writes_strict_json_with_null_for_not_reached(tmp_path):
    out = tmp_path / "track.json"
    # The feedforward alone never balances: the run fails and has no swing-up time.
    assert main(["track", "--controller", "feedforward", "--json", str(out)]) == 0
    summary = _strict_load(out)
    assert summary["success"] is False
    assert summary["swing_up_time"] is None


def _one_line_error(capsys, command):
    err = capsys.readouterr().err
    assert err.startswith(f"dip-swingup {command}: ")
    assert err.count("\n") == 1 and "Traceback" not in err
    return err


@pytest.mark.parametrize("command", ["track", "robustness"])
def test_rl_without_the_extra_is_one_line(monkeypatch, capsys, command):
    # None in sys.modules makes the import fail as if the package were not installed.
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    args = ["--scenario", "nominal"] + (["--controller", "rl"] if command == "track" else
                                        ["--controllers", "rl", "--trials", "1", "--jobs", "1"])
    assert main([command, *args]) == 2
    assert "'rl' extra" in _one_line_error(capsys, command)


@pytest.mark.parametrize("command", ["train-rl", "eval-rl"])
def test_the_rl_commands_without_the_extra_are_one_line(monkeypatch, capsys, tmp_path, command):
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)
    args = ["--steps", "1", "--out", str(tmp_path / "run")] if command == "train-rl" else \
        ["--episodes", "1"]
    assert main([command, *args]) == 2
    assert "'rl' extra" in _one_line_error(capsys, command)


def _require_rl_extra():
    for module in ("torch", "stable_baselines3", "sb3_contrib"):
        pytest.importorskip(module)


@pytest.mark.parametrize("command", ["train-rl", "eval-rl"])
def test_an_unknown_pendulum_is_one_line_in_the_rl_commands(capsys, tmp_path, command):
    _require_rl_extra()
    run = tmp_path / "run"
    args = ["--steps", "1", "--out", str(run)] if command == "train-rl" else ["--episodes", "1"]
    assert main([command, "--pendulum", "quad", *args]) == 2
    assert "unknown pendulum 'quad'" in _one_line_error(capsys, command)
    assert not run.exists()  # refused before anything was written


def test_eval_rl_refuses_the_committed_policy_on_another_pendulum_in_one_line(capsys):
    _require_rl_extra()
    assert main(["eval-rl", "--episodes", "1", "--pendulum", "tip"]) == 2
    err = _one_line_error(capsys, "eval-rl")
    assert "trained on pendulum 'dip' (2 links)" in err and "pendulum 'tip' (3 links)" in err


def test_a_swing_up_that_cannot_be_solved_is_one_line_in_robustness(monkeypatch, capsys):
    from controllers.errors import SolverDidNotConverge
    from dip_swingup import catalog

    def unsolvable(kind, tf, params=None, winding="best"):
        raise SolverDidNotConverge("indirect", tf, float("nan"), 0, "every start failed")

    monkeypatch.setattr(catalog, "reference_trajectory", unsolvable)
    assert main(["robustness", "--scenario", "nominal", "--trials", "1", "--jobs", "1",
                 "--controllers", "tvlqr"]) == 2
    assert "did not converge for tf=2.2 s" in _one_line_error(capsys, "robustness")


def test_info_with_no_links_is_one_line(capsys):
    assert main(["info", "--links", "0"]) == 2
    assert "--links" in _one_line_error(capsys, "info")


def test_info_json_is_strict(capsys):
    assert main(["info", "--json"]) == 0
    info = json.loads(capsys.readouterr().out,
                      parse_constant=lambda c: pytest.fail(f"not JSON: {c}"))
    assert set(info["symbols"]) >= {"M", "m1", "m2", "l1"}


def test_merge_refuses_a_file_with_an_older_summary_schema(tmp_path, capsys):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    base = ["robustness", "--scenario", "nominal", "--trials", "1", "--jobs", "1"]
    assert main(base + ["--controllers", "feedforward", "--json", str(a)]) == 0
    capsys.readouterr()
    old = json.loads(a.read_text())
    del old["controllers"]["feedforward"]["swing_up_time_mean"]
    a.write_text(json.dumps(old))
    assert main(base + ["--controllers", "tvlqr", "--merge", str(a), "--json", str(b)]) == 2
    err = _one_line_error(capsys, "robustness")
    assert "swing_up_time_mean" in err and "re-run" in err
    assert not b.exists()


def test_drawing_a_figure_leaves_the_callers_backend_alone(tmp_path, optimal):
    import matplotlib

    from controllers.optimal.plots import plot_effort_curve
    from dip_env.plots import plot_tracking

    before = matplotlib.get_backend()
    matplotlib.use("svg")
    try:
        record = [(t, optimal.state(t), float(optimal.control(t))) for t in (0.0, 1.0, 2.2)]
        plot_tracking(record, optimal, tmp_path / "track.png")
        plot_effort_curve([2.0, 2.2], [80.5, 74.2], tmp_path / "curve.png")
        assert matplotlib.get_backend() == "svg"
        assert (tmp_path / "track.png").read_bytes()[:4] == b"\x89PNG"
    finally:
        matplotlib.use(before)


def test_track_pins_the_reference_winding(tmp_path, capsys):
    runs = {}
    for winding in (None, "paper", "1,1"):
        out = tmp_path / f"{winding}.json"
        extra = [] if winding is None else ["--winding", winding]
        assert main(["track", "--controller", "feedforward", *extra, "--json", str(out)]) == 0
        runs[winding] = _strict_load(out)
    # The default is chosen for robustness, on the DIP the cheapest winding (recorded as the
    # one tracked); "paper" what the paper's method finds; a pinned (pi, pi) the cheapest
    # extremal of that end state, which the shipped library holds.
    assert runs[None]["winding"] == [1, -1] and runs["1,1"]["winding"] == [1, 1]
    assert runs["paper"]["J_reference"] == pytest.approx(74.1595, abs=1e-4)
    assert runs[None]["J_reference"] < runs["1,1"]["J_reference"] < runs["paper"]["J_reference"] - 10
    capsys.readouterr()
    assert main(["track", "--winding", "2,1"]) == 2
    assert "odd integers" in _one_line_error(capsys, "track")
    assert main(["track", "--winding", "1,x"]) == 2
    assert "--winding" in _one_line_error(capsys, "track")


def test_a_reference_held_on_the_track_is_said_and_recorded(tmp_path, capsys):
    """The triple's (1, 1, -1) extremal at 2.8 s leaves the +-1 m track: `solve` says so, and
    `track` tracks the cheapest swing-up within the re-plans' 0.9 m, says so, and writes it."""
    assert main(["solve", "--pendulum", "tip", "--tf", "2.8", "--winding", "1,1,-1"]) == 0
    said = capsys.readouterr().out
    assert ("off the +-1 m track: `track` and `robustness` track the cheapest swing-up "
            "within +-0.9 m instead") in said
    scenario = tmp_path / "short.json"
    scenario.write_text(json.dumps({"name": "short", "pendulum": "tip", "tf": 2.8,
                                    "winding": [1, 1, -1]}))
    out = tmp_path / "track.json"
    assert main(["track", "--scenario", str(scenario), "--controller", "feedforward",
                 "--json", str(out)]) == 0
    said = capsys.readouterr().out
    held = _strict_load(out)["reference_held_on_track"]
    assert held["cart_limit"] == pytest.approx(0.9) and held["reach"] > 1.0
    assert (f"reference held within +-0.9 m of the +-1 m track: the extremal reaches "
            f"{held['reach']:.3f} m, J {held['cost']:.2f} -> ") in said
    assert _strict_load(out)["J_reference"] > held["cost"]
