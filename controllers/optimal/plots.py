"""Figures of the swing-up: the paper's Figs. 3-9 and the effort-time curve J*(t_f).

Made with matplotlib's object interface (files only, no display needed, and the caller's pyplot
backend is left alone).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

__all__ = ["plot_swingup", "plot_effort_curve"]

#: (file stem, title, state index or "u", unit, paper figure)
_PANELS_N2 = (
    ("cart_position", "Cart position", 0, "m", 3),
    ("cart_velocity", "Cart velocity", 3, "m/s", 4),
    ("theta1", "Link 1 angle", 1, "rad", 5),
    ("theta1_rate", "Link 1 angular velocity", 4, "rad/s", 6),
    ("theta2", "Link 2 angle", 2, "rad", 7),
    ("theta2_rate", "Link 2 angular velocity", 5, "rad/s", 8),
    ("force", "Cart force", "u", "N", 9),
)


def _panels(n_links):
    if n_links == 2:
        return _PANELS_N2
    nq = n_links + 1
    out = [("cart_position", "Cart position", 0, "m", None),
           ("cart_velocity", "Cart velocity", nq, "m/s", None)]
    for i in range(1, n_links + 1):
        out.append((f"theta{i}", f"Link {i} angle", i, "rad", None))
        out.append((f"theta{i}_rate", f"Link {i} angular velocity", nq + i, "rad/s", None))
    out.append(("force", "Cart force", "u", "N", None))
    return tuple(out)


def plot_swingup(trajectories, directory, labels=None, n_points: int = 600) -> list[str]:
    """One PNG per quantity (the paper's Figs. 3-9), all trajectories on the same axes.

    Parameters
    ----------
    trajectories : sequence of Trajectory
        Same model and t_f, e.g. (inversion-based, optimal).
    directory : str or path
        Created if missing.
    labels : sequence of str, optional
        Legend entries; default the trajectories' methods.
    n_points : int
        Samples per curve.

    Returns
    -------
    list of str
        The written files, plus ``swingup_overview.png`` with all panels.
    """
    trajectories = list(trajectories)
    if not trajectories:
        raise ValueError("no trajectories to plot")
    labels = list(labels) if labels is not None else [tr.method for tr in trajectories]
    if len(labels) != len(trajectories):
        raise ValueError(f"{len(labels)} labels for {len(trajectories)} trajectories")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    panels = _panels(trajectories[0].n_links)
    written = []
    ncols = 2
    nrows = int(np.ceil(len(panels) / ncols))
    fig_all = Figure(figsize=(11, 2.6 * nrows))
    axes_all = fig_all.subplots(nrows, ncols, squeeze=False)
    for k, (stem, title, index, unit, fig_no) in enumerate(panels):
        fig = Figure(figsize=(6, 3.6))
        ax = fig.subplots()
        ax_all = axes_all.flat[k]
        for tr, label in zip(trajectories, labels):
            t = np.linspace(0.0, tr.tf, n_points)
            y = tr.control(t) if index == "u" else tr.state(t)[:, index]
            for a in (ax, ax_all):
                a.plot(t, y, label=label)
        for a in (ax, ax_all):
            a.set_xlabel("t (s)")
            a.set_ylabel(unit)
            a.set_title(title + (f" (paper Fig. {fig_no})" if fig_no else ""))
            a.grid(True, alpha=0.3)
            a.legend(fontsize=8)
        fig.tight_layout()
        path = directory / f"{stem}.png"
        fig.savefig(path, dpi=120)
        written.append(str(path))
    for ax in list(axes_all.flat)[len(panels):]:
        ax.axis("off")
    fig_all.tight_layout()
    path = directory / "swingup_overview.png"
    fig_all.savefig(path, dpi=110)
    written.append(str(path))
    return written


def plot_effort_curve(tfs, costs, path, inversion_costs=None, winners=None, per_winding=None,
                      points=None) -> str:
    """J*(t_f) against the swing-up time, optionally per winding and with marked points.

    Parameters
    ----------
    tfs : sequence of float, shape (m,)
        Swing-up times (s).
    costs : sequence of float, shape (m,)
        J* (N^2 s): the envelope over windings when ``per_winding`` is given; NaN
        where none was found.
    path : str or path
        PNG file to write (folders created).
    inversion_costs : sequence of float, shape (m,), optional
        The inversion-based J, drawn dashed.
    winners : sequence of str, shape (m,), optional
        A label per point (e.g. the winning start or winding).
    per_winding : dict, optional
        {label: costs of shape (m,)}, one thin curve each.
    points : sequence of tuple, optional
        Single points to mark as (tf, J, label), e.g. the paper's value.

    Returns
    -------
    str
        The path written.
    """
    tfs = np.asarray(tfs, float)
    costs = np.asarray(costs, float)
    if tfs.shape != costs.shape:
        raise ValueError(f"tfs {tfs.shape} and costs {costs.shape} differ in shape")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(7, 4.4))
    ax = fig.subplots()
    for label, values in (per_winding or {}).items():
        values = np.asarray(values, float)
        if values.shape != tfs.shape:
            raise ValueError(f"per_winding[{label!r}] has shape {values.shape}, not {tfs.shape}")
        ax.plot(tfs, values, ".-", lw=1, label=f"winding {label}")
    ax.plot(tfs, costs, "k-", lw=2.2, alpha=0.55,
            label="J* (best winding)" if per_winding else "optimal (indirect)")
    if inversion_costs is not None:
        ax.plot(tfs, np.asarray(inversion_costs, float), "s--", ms=3, label="inversion-based")
    if winners is not None:
        for tf, J, w in zip(tfs, costs, winners):
            if np.isfinite(J):
                ax.annotate(w, (tf, J), textcoords="offset points", xytext=(0, 6), fontsize=6,
                            ha="center", rotation=60)
    for tf, J, label in points or ():
        ax.plot([tf], [J], "*", ms=11, label=label)
    ax.set_xlabel("swing-up time t_f (s)")
    ax.set_ylabel("J = ∫ 0.5 u² dt (N² s)")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    return str(path)
