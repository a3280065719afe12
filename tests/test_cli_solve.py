"""The ``dip-swingup solve`` and ``sweep`` subcommands (thin wrappers; quick cases only)."""

import json

import numpy as np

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
