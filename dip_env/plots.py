"""Figures of tracking runs and of the robustness benchmark.

Figures are made with matplotlib's object interface (:class:`matplotlib.figure.Figure`)
and written to files, so that drawing them never changes the backend pyplot uses in the
caller's session.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_tracking", "plot_robustness"]

_STYLES = ("-", "--", "-.", ":")
_MARKERS = ("o", "s", "^", "v", "D", "x")


def _figure(**kwargs):
    from matplotlib.figure import Figure

    return Figure(**kwargs)


def plot_tracking(record, reference, path, *, title="", replan=None):
    """Reference against the simulated closed loop: cart, angles, force.

    Parameters
    ----------
    record : list of (t, state, force)
        From :func:`dip_env.bench.run_trial`; state shape (2(N+1),).
    reference : dip_env.protocols.ReferenceTrajectory
        The reference the run tracked.
    path : str or Path
        PNG file to write.
    replan : (float, ReferenceTrajectory), optional
        A re-planned remainder and the time (s) it starts, drawn dotted.
    """
    t = np.array([r[0] for r in record])
    x = np.array([r[1] for r in record])
    u = np.array([r[2] for r in record])
    n = reference.params.n_links
    tr = np.linspace(0.0, reference.tf, 400)
    xr = reference.state(tr)
    fig = _figure(figsize=(7, 7))
    axes = fig.subplots(3, 1, sharex=True)
    axes[0].plot(tr, xr[:, 0], "k--", label="reference")
    axes[0].plot(t, x[:, 0], label="MuJoCo, closed loop")
    axes[0].set_ylabel("cart x (m)")
    for i in range(n):
        axes[1].plot(tr, xr[:, 1 + i], "--", color=f"C{i}", label=f"reference th{i + 1}")
        axes[1].plot(t, x[:, 1 + i], color=f"C{i}", label=f"th{i + 1}")
    axes[1].set_ylabel("angle (rad)")
    axes[2].plot(tr, reference.control(tr), "k--", label="feedforward u*(t)")
    axes[2].step(t, u, where="post", label="applied force")
    if replan is not None:
        t0, plan = replan
        tp = np.linspace(0.0, plan.tf, 300)
        xp = plan.state(tp)
        axes[0].plot(t0 + tp, xp[:, 0], "k:", label="re-planned")
        for i in range(n):
            axes[1].plot(t0 + tp, xp[:, 1 + i], ":", color=f"C{i}", lw=2)
        axes[2].plot(t0 + tp, plan.control(tp), "k:", label="re-planned u(t)")
    axes[2].set_ylabel("force (N)")
    axes[2].set_xlabel("t (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def plot_robustness(sweep: dict, path):
    """Success rate against level, one panel per criterion, one line per controller.

    Parameters
    ----------
    sweep : dict
        ``{"criteria": {criterion: {"levels": [...], "controllers": {name:
        [{"success_rate", "ci_low", "ci_high"} or {"unavailable"}, ...]}}}}`` as
        written by ``dip-swingup robustness --criteria``.
    path : str or Path
        PNG file to write.
    """
    criteria = sweep["criteria"]
    cols = 4
    rows = int(np.ceil(len(criteria) / cols))
    fig = _figure(figsize=(4 * cols, 3 * rows))
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax, (name, entry) in zip(axes.ravel(), criteria.items()):
        levels = np.asarray(entry["levels"], float)
        for j, (ctrl, stats) in enumerate(entry["controllers"].items()):
            # A level where the controller could not be built (``{"unavailable": why}``)
            # is a gap in its line.
            rate, low, high = (np.array([s.get(key, np.nan) for s in stats], float)
                               for key in ("success_rate", "ci_low", "ci_high"))
            # Curves often coincide: thicker lines first and distinct styles keep each visible.
            ax.plot(levels, rate, linestyle=_STYLES[j % len(_STYLES)],
                    marker=_MARKERS[j % len(_MARKERS)], color=f"C{j}", label=ctrl, ms=4,
                    lw=max(0.8, 3.0 - 0.6 * j))
            ax.fill_between(levels, low, high, color=f"C{j}", alpha=0.07)
        ax.set_title(name, fontsize=9)
        ax.set_ylim(-0.05, 1.05)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(criteria):]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=7)
    for ax in axes[:, 0]:
        ax.set_ylabel("success rate (Wilson 95%)")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
