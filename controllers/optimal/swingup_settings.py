"""The tuned numbers of the swing-up pipeline (:func:`controllers.optimal.swingup.solve`), and
how a pendulum nobody tuned gets its own."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from dip_env.model import PendulumParams

from controllers.derived import scaling
from controllers.tuning import load_settings

__all__ = ["SwingupSettings"]


@dataclass(frozen=True)
class SwingupSettings:
    """The tuned numbers of the swing-up pipeline.

    The defaults are the DIP's, for a pendulum nobody tuned; :meth:`for_pendulum` loads the
    values tuned for a pendulum (``controllers/tuned/<pendulum>/swingup.yaml``, whose ``why``
    says how they were chosen).

    Attributes
    ----------
    delay_from_tf : float
        The swing-up time (s) the ``"delayed"`` start solves first and then starts late.
    longest_cold_tf : float
        The longest swing-up time (s) the starts solve at for a pendulum without an extremal
        library of its own. A longer t_f gets the cheaper of the optima at this time and at
        ``delay_from_tf``, started late (waiting while hanging is free), as a library's
        cheapest extremal does beyond its range: over a long horizon the cold starts' 100
        direct intervals cannot resolve the swing.
    library_intervals_per_second : float
        Initial intervals per second of t_f of the indirect solve from a stored extremal
        (:func:`controllers.optimal.swingup.library_intervals`).
    library_newton_iterations : int
        Newton iterations per mesh of the indirect solve from a stored extremal: from a
        guess this close it converges in a few or not at all, and a failure should cost
        little.
    direct_fallback_intervals : int
        Direct intervals of the library start's fallback (then
        :func:`controllers.optimal.library.refine_intervals`).
    refine_newton_iterations : int
        Newton iterations per mesh of the indirect solve from a cold start (of 2,235 that
        converged within 100 on the 21 cases of docs/guide/solving.md, 252 needed more than
        30); a winding has few, where ``"transfer"``'s twenty-odd keep the solver's 30.
    """

    delay_from_tf: float = 2.5
    longest_cold_tf: float = 6.0
    library_intervals_per_second: float = 34
    library_newton_iterations: int = 20
    direct_fallback_intervals: int = 200
    refine_newton_iterations: int = 60

    def __post_init__(self):
        for name in ("delay_from_tf", "longest_cold_tf", "library_intervals_per_second"):
            value = getattr(self, name)
            if (isinstance(value, bool) or not isinstance(value, (int, float))
                    or not np.isfinite(value) or value <= 0):
                raise ValueError(f"SwingupSettings.{name} must be a positive number, "
                                 f"got {value!r}")
        for name in ("library_newton_iterations", "direct_fallback_intervals",
                     "refine_newton_iterations"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"SwingupSettings.{name} must be a positive integer, "
                                 f"got {value!r}")

    @classmethod
    def derived(cls, params: PendulumParams, reference: PendulumParams,
                tuned: "SwingupSettings") -> "SwingupSettings":
        """The settings of a pendulum nobody tuned, from those of ``reference``
        (:func:`controllers.tuning.load_settings`): the delayed start's time and the longest
        cold one by the ratio of the time scales (:func:`controllers.derived.scaling`), the
        intervals per second of t_f by its inverse (the same intervals per unit of the
        pendulum's own time); the iteration and interval counts unchanged."""
        time_ratio = scaling(params, reference).time
        return replace(tuned, delay_from_tf=tuned.delay_from_tf * time_ratio,
                       longest_cold_tf=tuned.longest_cold_tf * time_ratio,
                       library_intervals_per_second=tuned.library_intervals_per_second
                       / time_ratio)

    @classmethod
    def for_pendulum(cls, params: PendulumParams) -> "SwingupSettings":
        """The settings tuned for a pendulum (:func:`controllers.tuning.load_settings`)."""
        return load_settings(cls, params, "swingup")
