"""The logs of a training run: Monitor episode CSVs and the learning-curve figure."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

__all__ = ["read_monitor_logs", "plot_learning_curve"]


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
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
