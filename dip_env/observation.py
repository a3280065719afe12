"""The observation layout of ``DIPSwingUp-v0`` and its conversions to the paper's state.

The observation of an N-link environment has 3N + 2 entries::

    [x, sin th_1 .. sin th_N, cos th_1 .. cos th_N, x', th_1' .. th_N']

and the paper's state 2(N + 1)::

    [x, th_1 .. th_N, x', th_1' .. th_N']

with absolute angles from the downward vertical (rad) and rates in m/s, rad/s.
"""

from __future__ import annotations

import numpy as np

__all__ = ["observation_size", "state_from_observation", "observation_from_state"]


def observation_size(n_links: int) -> int:
    """Length of the observation of an N-link environment: 3N + 2."""
    return 3 * int(n_links) + 2


def state_from_observation(observation, n_links: int) -> np.ndarray:
    """Paper state from a ``DIPSwingUp`` observation, or from a batch of them.

    Parameters
    ----------
    observation : ndarray, shape (3N+2,) or (B, 3N+2)
        [x, sin th_1..N, cos th_1..N, x', th_1'..th_N'], one row per episode for a batch.
    n_links : int
        N.

    Returns
    -------
    ndarray, shape (2(N+1),) or (B, 2(N+1))
        [x, th_1..N, x', th_1'..th_N'] with angles in (-pi, pi].

    Raises
    ------
    ValueError
        If the observation (or a row) does not have 3N + 2 entries.
    """
    obs = np.asarray(observation, float)
    n = int(n_links)
    if obs.ndim not in (1, 2) or obs.shape[-1] != observation_size(n):
        raise ValueError(f"observation must have shape ({observation_size(n)},) or "
                         f"(B, {observation_size(n)}) for {n} links, got {obs.shape}")
    angles = np.arctan2(obs[..., 1:1 + n], obs[..., 1 + n:1 + 2 * n])
    return np.concatenate((obs[..., :1], angles, obs[..., 1 + 2 * n:]), axis=-1)


def observation_from_state(x, n_links: int) -> np.ndarray:
    """The ``DIPSwingUp`` observation of a paper state, the inverse of :func:`state_from_observation`.

    Parameters
    ----------
    x : ndarray, shape (2(N+1),)
        [x, th_1..N, x', th_1'..th_N'].
    n_links : int
        N.

    Returns
    -------
    ndarray, shape (3N+2,)

    Raises
    ------
    ValueError
        If the state does not have 2(N + 1) entries.
    """
    x = np.asarray(x, float)
    n = int(n_links)
    if x.shape != (2 * (n + 1),):
        raise ValueError(f"state must have shape ({2 * (n + 1)},) for {n} links, got {x.shape}")
    th = x[1:1 + n]
    return np.concatenate(([x[0]], np.sin(th), np.cos(th), x[1 + n:]))
