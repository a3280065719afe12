"""The ``dip-swingup solve`` and ``sweep`` subcommands (thin wrappers; quick cases only).

The bounds of ``solve``: one line when it fails, beyond the library's range, progress only on a
terminal (the pipeline's side: tests/test_solve_bounds.py).
"""

import json
import sys

import numpy as np

from controllers.optimal.library import shipped_library
from controllers.optimal.trajectory import Trajectory
from dip_swingup.cli import main


def test_solve_writes_summary_trajectory_and_plots(tmp_path, capsys):
    summary_path, traj_path = tmp_path / "s.json", tmp_path / "t.npz"
    code = main(["solve", "--tf", "2.2", "--winding", "1,1", "--starts", "inversion",
                 "--json", str(summary_path), "--out", str(traj_path),
                 "--plots", str(tmp_path / "plots")])
    assert code == 0
    summary = json.loads(summary_path.read_text())
    for key in ("tf", "winding", "windings", "p_inversion", "J_inversion", "J_optimal",
                "J_direct", "direct_descent", "cart_range_inversion", "cart_range_optimal",
                "max_force_inversion", "max_force_optimal", "max_residual", "solve_seconds",
                "method"):
        assert key in summary, key
    assert len(summary["p_inversion"]) == 4 and summary["method"] == "indirect"
    assert summary["winding"] == [1, 1] and list(summary["windings"]) == ["1,1"]
    assert f"{summary['J_optimal']:.4f}" == "74.1595" and abs(summary["direct_descent"]) < 1e-5
    traj = Trajectory.load(traj_path)
    assert np.isclose(traj.cost, summary["J_optimal"])
    assert len(list((tmp_path / "plots").glob("*.png"))) == 8
    assert "p_inversion" in capsys.readouterr().out


def test_solve_failure_is_one_line_and_exit_code_2(capsys):
    assert main(["solve", "--tf", "0.2", "--starts", "inversion"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "did not converge" in err[0]


def test_sweep_rejects_bad_range(capsys):
    assert main(["sweep", "--tf-min", "3", "--tf-max", "2"]) == 2
    assert "tf-min" in capsys.readouterr().err


def test_solve_default_takes_the_best_winding(tmp_path):
    summary_path = tmp_path / "s.json"
    assert main(["solve", "--tf", "2.2", "--json", str(summary_path)]) == 0
    summary = json.loads(summary_path.read_text())
    assert summary["winding"] == [1, -1] and set(summary["windings"]) == {"1,1", "1,-1"}
    assert summary["J_optimal"] == min(v["J"] for v in summary["windings"].values())


def test_solve_rejects_a_malformed_winding(capsys):
    assert main(["solve", "--winding", "1,2"]) == 2
    assert "odd" in capsys.readouterr().err


def test_sweep_draws_every_winding(tmp_path):
    out = tmp_path / "sweep.json"
    assert main(["sweep", "--tf-min", "2.0", "--tf-max", "2.2", "--num", "2", "--json",
                 str(out), "--plots", str(tmp_path)]) == 0
    points = json.loads(out.read_text())["points"]
    assert [set(p["J_windings"]) for p in points] == [{"1,1", "1,-1"}] * 2
    assert (tmp_path / "effort_curve.png").stat().st_size > 0


def test_a_failure_is_one_line_that_says_what_to_try(capsys):
    assert main(["solve", "--tf", "0.3", "--starts", "inversion"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and len(err[0]) < 400, err
    assert "tried 2 of 2 winding(s), 2 start(s)" in err[0] and "--starts" in err[0]
    assert "library's range 1.5-6 s" in err[0]


def test_beyond_the_library_the_delayed_extremal_is_the_floor(tmp_path):
    delayed_j, _ = shipped_library().bound(10.0, (1, -1))  # the 6 s extremal, started late
    out = tmp_path / "s.json"
    # 10 s is beyond 1.5 x 6 s: the extremal refined on 9 s, started late (--tf 30 likewise,
    # timed in benchmarks/bench_solve_bounds.py).
    assert main(["solve", "--tf", "10", "--winding", "1,-1", "--json", str(out)]) == 0
    summary = json.loads(out.read_text())
    assert summary["J_optimal"] <= delayed_j and summary["method"] == "delayed"
    assert summary["starts"]["library"]["beyond_longest_tf"] == 6.0
    assert summary["starts"]["inversion"] == "not run: beyond the library's range"


def test_progress_only_on_a_terminal(capsys, monkeypatch):
    assert main(["solve", "--tf", "2.2", "--winding", "1,1"]) == 0
    assert capsys.readouterr().err == ""
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True)
    assert main(["solve", "--tf", "2.2", "--winding", "1,1"]) == 0
    assert "winding 1,1: library" in capsys.readouterr().err


def test_a_failed_winding_is_one_short_clause_and_its_starts_are_in_the_json(tmp_path, capsys):
    # From the inversion start alone, the DIP's winding (1, -1) at 2.2 s has no extremal and
    # (1, 1) has the paper's: the summary says so in a clause, and the JSON keeps what each
    # start did.
    summary_path = tmp_path / "s.json"
    assert main(["solve", "--tf", "2.2", "--starts", "inversion",
                 "--json", str(summary_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    failed = [line for line in lines if line.startswith("  winding 1,-1:")]
    assert failed == [f"  winding 1,-1: failed (no start converged; each start's outcome in "
                      f"{summary_path})"]
    error = json.loads(summary_path.read_text())["windings"]["1,-1"]["error"]
    assert error.startswith("no start converged: ") and "inversion" in error
