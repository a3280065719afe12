"""The logs of a training run: Monitor episode CSVs and the learning-curve figure."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

__all__ = ["read_monitor_logs", "read_benchmark_checks", "plot_learning_curve", "plot_seed_curves"]


def read_monitor_logs(directory) -> dict:
    """Episodes of the Monitor CSVs ``train_*.monitor.csv`` in ``directory``, in time order.

    Parameters
    ----------
    directory : str or Path
        The ``monitor/`` directory of a run written by :func:`controllers.rl.train`.

    Returns
    -------
    dict
        ``reward`` (episode return), ``length`` (steps), ``time`` (s since the
        start), ``timesteps`` (cumulative env steps at the episode's end), each an
        ndarray of shape (episodes,).

    Raises
    ------
    ValueError
        When there is no such file, or one lacks the Monitor header line.
    """
    rows = []
    files = sorted(Path(directory).glob("train_*.monitor.csv"))
    if not files:
        raise ValueError(f"no train_*.monitor.csv in {directory}")
    for path in files:
        with path.open() as fh:
            first = fh.readline()
            if not first.startswith("#"):
                raise ValueError(f"{path} is not a Monitor log (no JSON header line)")
            for row in csv.DictReader(fh):
                rows.append((float(row["t"]), float(row["r"]), int(row["l"])))
    rows.sort()
    t = np.array([r[0] for r in rows])
    r = np.array([r[1] for r in rows])
    lengths = np.array([r[2] for r in rows], int)
    return {"reward": r, "length": lengths, "time": t, "timesteps": np.cumsum(lengths)}


def plot_learning_curve(run_dir, path, title: str = "learning curve", selected=None):
    """Episode return vs env steps from the Monitor logs, with the benchmark evaluations.

    Parameters
    ----------
    run_dir : str or Path
        A directory written by :func:`controllers.rl.train` (``monitor/``,
        ``benchmark_evals.csv``).
    path : str or Path
        PNG to write.
    title : str
        Figure title.
    selected : int, optional
        Timesteps of the snapshot kept as the policy: drawn as a vertical line.

    Returns
    -------
    str or Path
        ``path``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run_dir = Path(run_dir)
    logs = read_monitor_logs(run_dir / "monitor")
    fig, ax = plt.subplots(figsize=(7, 4))
    steps = logs["timesteps"]
    per_step = logs["reward"] / np.maximum(logs["length"], 1)
    ax.plot(steps, per_step, ".", ms=2, alpha=0.3, color="C0",
            label="episode (mean reward per step)")
    window = max(1, min(50, len(per_step) // 10))
    if len(per_step) >= window:
        smooth = np.convolve(per_step, np.ones(window) / window, mode="valid")
        ax.plot(steps[window - 1:], smooth, color="C0", label=f"running mean of {window}")
    if selected is not None:
        ax.axvline(int(selected), color="k", ls="--", lw=1,
                   label=f"kept snapshot ({selected} steps)")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("training reward per step")
    ax.grid(alpha=0.3)
    bench = run_dir / "benchmark_evals.csv"
    if bench.is_file():
        with bench.open() as fh:
            rows = list(csv.DictReader(fh))
        if rows:
            ax2 = ax.twinx()
            # Files of single-trial checks (the nominal policy's) have no trials column.
            trials = [int(r.get("trials") or 1) for r in rows]
            ax2.step([int(r["timesteps"]) for r in rows],
                     [int(r["success"]) / n for r, n in zip(rows, trials)],
                     where="post", color="C3",
                     label=("nominal benchmark success" if max(trials) == 1 else
                            f"benchmark check: successes of {max(trials)} tuning trials"))
            ax2.set_ylim(-0.05, 1.05)
            if max(trials) == 1:
                ax2.set_yticks([0, 1], ["fail", "success"])
            else:
                ax2.set_ylabel("success fraction")
            ax2.legend(loc="lower right", fontsize=8)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(title)
    return _saved(fig, path)


def read_benchmark_checks(run_dir) -> dict:
    """The benchmark checks of a training run (``benchmark_evals.csv``).

    Parameters
    ----------
    run_dir : str or Path
        A directory written by :func:`controllers.rl.train`.

    Returns
    -------
    dict
        ``timesteps`` (int) and ``success_fraction`` (successes / trials of each check),
        ndarrays of shape (checks,); ``trials`` (int, the trials per check).

    Raises
    ------
    ValueError
        When the run has no such file, or it has no check.
    """
    path = Path(run_dir) / "benchmark_evals.csv"
    if not path.is_file():
        raise ValueError(f"{run_dir} has no benchmark_evals.csv: not a train-rl run directory")
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ValueError(f"{path} has no benchmark check")
    trials = [int(r.get("trials") or 1) for r in rows]
    return {"timesteps": np.array([int(r["timesteps"]) for r in rows]),
            "success_fraction": np.array([int(r["success"]) / n for r, n in zip(rows, trials)]),
            "trials": max(trials)}


def plot_seed_curves(runs, path, title: str = "learning curves", selected=None):
    """The learning curves of several seeds of one configuration, in one figure.

    Top: the running mean (over 50 episodes) of the training reward per step against env
    steps, one line per seed. Bottom: the fraction of each benchmark check's tuning trials
    won, per seed, with the kept snapshot of each seed marked.

    Parameters
    ----------
    runs : mapping
        Label (e.g. ``"seed 0"``) to run directory (:func:`controllers.rl.train`'s ``out``).
    path : str or Path
        PNG to write.
    title : str
        Figure title.
    selected : mapping, optional
        Label to the timesteps of the snapshot kept for that seed.

    Returns
    -------
    str or Path
        ``path``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    selected = dict(selected or {})
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for i, (label, run_dir) in enumerate(runs.items()):
        color = f"C{i}"
        logs = read_monitor_logs(Path(run_dir) / "monitor")
        per_step = logs["reward"] / np.maximum(logs["length"], 1)
        window = max(1, min(50, len(per_step)))
        smooth = np.convolve(per_step, np.ones(window) / window, mode="valid")
        top.plot(logs["timesteps"][window - 1:], smooth, color=color, label=label)
        checks = read_benchmark_checks(run_dir)
        bottom.step(checks["timesteps"], checks["success_fraction"], where="post",
                    color=color, label=label)
        if label in selected:
            at = int(selected[label])
            bottom.axvline(at, color=color, ls="--", lw=1)
    top.set_ylabel("training reward per step\n(running mean of 50 episodes)")
    top.grid(alpha=0.3)
    top.legend(fontsize=8, loc="upper left")
    bottom.set_ylabel(f"benchmark check:\nfraction of {checks['trials']} tuning trials won")
    bottom.set_xlabel("environment steps")
    bottom.set_ylim(-0.05, 1.05)
    bottom.grid(alpha=0.3)
    if selected:
        bottom.plot([], [], color="k", ls="--", lw=1, label="kept snapshot")
    bottom.legend(fontsize=8, loc="upper left")
    top.set_title(title)
    return _saved(fig, path)


def _saved(fig, path):
    """Write a figure to ``path`` (its folder made) at 120 dpi, close it, return ``path``."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
