"""The scales of a pendulum: its weight, gravity moment, track and natural frequency.

What a setting tuned on one pendulum (in N, N m, m, s, rad/s) becomes on another is the
setting times the ratio of one of these scales (used by
:func:`dip_env.bench.scenario.scaled_scenario` and :mod:`controllers.derived`):

========  ==========================================================================
scale     of a pendulum
========  ==========================================================================
force     its weight (M + sum m_i) g (N): what cart friction, cart pushes and the force
          that accelerates cart and links alike grow with
moment    sum m_i a_i g (N m): the links' gravity moments about their joints, what a
          joint's Coulomb friction is in proportion to
length    the track's half length (m): the room the cart has
rate      the geometric mean of the upright linearisation's N unstable eigenvalues (1/s),
          the pendulum's natural frequency for any N (for one link on a heavy cart
          sqrt(m a g / (I + m a^2)))
time      1 / rate (s)
========  ==========================================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .dynamics import ChainDynamics
from .params import PendulumParams

__all__ = ["PendulumScales", "pendulum_scales"]


@dataclass(frozen=True)
class PendulumScales:
    """The scales of one pendulum (see the module's table).

    Attributes
    ----------
    force : float
        Weight (M + sum m_i) g (N).
    moment : float
        sum m_i a_i g (N m).
    length : float
        Track half length (m).
    rate : float
        Geometric mean of the upright linearisation's unstable eigenvalues (1/s).
    """

    force: float
    moment: float
    length: float
    rate: float

    @property
    def time(self) -> float:
        """1 / rate (s)."""
        return 1.0 / self.rate


@lru_cache(maxsize=64)
def pendulum_scales(params: PendulumParams) -> PendulumScales:
    """The force, moment, length and rate scales of a pendulum.

    Parameters
    ----------
    params : PendulumParams

    Returns
    -------
    PendulumScales
    """
    g = params.gravity
    dynamics = ChainDynamics(params)
    A, _ = dynamics.jacobians(dynamics.upright_state, 0.0)
    eig = np.linalg.eigvals(A).real
    unstable = np.sort(eig[eig > 1e-9])[-params.n_links:]
    return PendulumScales(
        force=(params.cart_mass + sum(params.link_masses)) * g,
        moment=sum(m * a for m, a in zip(params.link_masses, params.com_distances)) * g,
        length=params.track_half_length,
        rate=math.exp(float(np.mean(np.log(unstable)))))
