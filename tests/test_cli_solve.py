"""The ``dip-swingup solve`` and ``sweep`` subcommands (thin wrappers; quick cases only)."""

import json

import numpy as np

from controllers.trajectory import Trajectory
from dip_swingup.cli import main


def test_solve_writes_summary_trajectory_and_plots(tmp_path, capsys):
    summary_path, traj_path = tmp_path / "s.json", tmp_path / "t.npz"
    code = main(["solve", "--tf", "2.2", "--starts", "inversion", "--json", str(summary_path),
                 "--out", str(traj_path), "--plots", str(tmp_path / "plots")])
    assert code == 0
    summary = json.loads(summary_path.read_text())
    for key in ("tf", "p_inversion", "J_inversion", "J_optimal", "J_direct",
                "cart_range_inversion", "cart_range_optimal", "max_force_inversion",
                "max_force_optimal", "max_residual", "solve_seconds", "method"):
        assert key in summary, key
    assert len(summary["p_inversion"]) == 4 and summary["method"] == "indirect"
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
