"""The rules that carry settings tuned for one pendulum to a pendulum nobody tuned.

A setting tuned on one pendulum (the *reference*, a shipped one) is a number in N, s, m or
rad/s. Carried unchanged to a pendulum of another size it is wrong in proportion: a 10 N
dither that keeps the DIP's joints slipping shakes a 0.8 kg bench-top pendulum off its
balance. Each rule multiplies such a number by the ratio of one scale of the new pendulum to
the same scale of the reference (:class:`Scaling`; the scales, force = weight, moment, length
= track, rate = natural frequency and time = 1 / rate, are
:func:`dip_env.model.scales.pendulum_scales`), so a pendulum twice the size gets the tuned
value in the same proportion to its own size.

The settings classes say which scale each of their fields follows (their ``derived``
classmethods, called by :func:`controllers.tuning.load_settings`); this module holds the
ratios of the scales and the rules several classes share (the Bryson excursions, per-link
values).
Angles (rad), counts of control periods and switches are not scaled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

from dip_env.model import PendulumParams
from dip_env.model.scales import pendulum_scales

__all__ = ["Scaling", "scaling", "per_link", "scaled_excursions", "scaled_replan_interval"]


@dataclass(frozen=True)
class Scaling:
    """Ratios of a pendulum's scales to the reference's: multiply a reference value by one.

    Attributes
    ----------
    force, moment, length, rate, time : float
        The pendulum's scale over the reference's (:class:`dip_env.model.scales.PendulumScales`);
        ``time = 1 / rate``.
    n_links, reference_links : int
        N of the pendulum and of the reference (for per-link values, :func:`per_link`).
    """

    force: float
    moment: float
    length: float
    rate: float
    time: float
    n_links: int
    reference_links: int

    @property
    def speed(self) -> float:
        """Cart rates (m/s): length / time."""
        return self.length * self.rate

    @property
    def force_intensity(self) -> float:
        """Random-walk intensities of a force (N / sqrt(s)): force / sqrt(time)."""
        return self.force / math.sqrt(self.time)

    @property
    def acceleration(self) -> float:
        """Accelerations (rad/s^2, and m/s^2 in filters that take one std for both): rate^2."""
        return self.rate ** 2

    @property
    def force_rate(self) -> float:
        """Rates of a force (N/s): force / time."""
        return self.force * self.rate


def scaling(params: PendulumParams, reference: PendulumParams) -> Scaling:
    """The ratios of ``params``' scales to ``reference``'s.

    Both are :func:`dip_env.model.scales.pendulum_scales`.

    Parameters
    ----------
    params : PendulumParams
        The pendulum the settings are for.
    reference : PendulumParams
        The pendulum the settings were tuned for.
    """
    new, ref = pendulum_scales(params), pendulum_scales(reference)
    return Scaling(force=new.force / ref.force, moment=new.moment / ref.moment,
                   length=new.length / ref.length, rate=new.rate / ref.rate,
                   time=new.time / ref.time, n_links=params.n_links,
                   reference_links=reference.n_links)


def per_link(value, factor: float, s: Scaling):
    """A number or a per-link tuple times ``factor``, the tuple fitted to the new N.

    A tuple of the reference's N entries (link 1 first) is carried link by link counted from
    the top (the top link's value to the top link), the lowest entry repeated for extra
    links below or the lowest dropped for fewer.

    Parameters
    ----------
    value : float or tuple of float
    factor : float
    s : Scaling
    """
    if not isinstance(value, (tuple, list)):
        return float(value) * factor
    values = [float(v) * factor for v in value]
    n = s.n_links
    if len(values) >= n:
        return tuple(values[len(values) - n:])
    return tuple([values[0]] * (n - len(values)) + values)


def scaled_excursions(excursions: Mapping, s: Scaling) -> dict:
    """Bryson excursions (``e_x, e_th, e_xd, e_thd, u``) carried to another pendulum.

    ``e_x`` (m) by the length, ``e_th`` (rad) unchanged, ``e_xd`` (m/s) by the speed
    (length x rate), ``e_thd`` (rad/s) by the rate, ``u`` (N) by the force (the weight: an
    LQR whose masses all double needs twice the force for the same closed loop).

    Parameters
    ----------
    excursions : mapping
        The reference's excursions; ``e_th`` and ``e_thd`` a number or one per link.
    s : Scaling
    """
    return {"e_x": float(excursions["e_x"]) * s.length,
            "e_th": per_link(excursions["e_th"], 1.0, s),
            "e_xd": float(excursions["e_xd"]) * s.speed,
            "e_thd": per_link(excursions["e_thd"], s.rate, s),
            "u": float(excursions["u"]) * s.force}


def scaled_replan_interval(interval: float | None, s: Scaling) -> float | None:
    """A re-planning mesh's collocation interval (s) carried to another pendulum.

    Times (n_state / n_state_ref)^3, n_state = 2(N + 1), the growth of a re-plan's work per
    node and iteration with the state dimension
    (:func:`controllers.optimal.replan.default_interval`), and not by the time scale. Where
    t_f follows the time scale too, the horizon and the lead do, and at the same interval the
    re-plan fills the same part of its lead. A scenario's t_f is its own, though
    (:func:`dip_env.bench.scenario.scaled_scenario` keeps it), so on a faster pendulum the
    same horizon meets a shorter lead (docs/design/realtime.md). None (the default mesh of
    the pendulum's N) stays None.

    Parameters
    ----------
    interval : float or None
        The reference's interval (s).
    s : Scaling
    """
    if interval is None:
        return None
    return float(interval) * ((s.n_links + 1) / (s.reference_links + 1)) ** 3
