"""Angle wrapping for the state layout [x, th_1..th_N, x', th_1'..th_N'].

One definition for every controller, estimator and benchmark criterion, so that
"how far from upright" means the same everywhere.
"""

from __future__ import annotations

import numpy as np

__all__ = ["wrap_angle", "wrap_angle_error", "upright_error"]


def wrap_angle(angle):
    """Angles wrapped to [-pi, pi).

    Parameters
    ----------
    angle : float or ndarray
        Angles (rad), any shape.

    Returns
    -------
    float or ndarray
        The same shape, ``(angle + pi) mod 2 pi - pi``.
    """
    return (np.asarray(angle, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def wrap_angle_error(error, n_dof: int):
    """Wrap the angle entries of a state error to [-pi, pi).

    Parameters
    ----------
    error : ndarray, shape (2(N+1),) or (m, 2(N+1))
        State difference; entries 1..N are angles (rad).
    n_dof : int
        N + 1.

    Returns
    -------
    ndarray
        A copy with entries 1..N wrapped; the cart entry and the rates unchanged.
    """
    error = np.array(error, dtype=float, copy=True)
    error[..., 1:n_dof] = wrap_angle(error[..., 1:n_dof])
    return error


def upright_error(angles):
    """Distance of each absolute link angle from the nearest upright (rad).

    Parameters
    ----------
    angles : ndarray, shape (..., N)
        Absolute angles th_i from the downward vertical (rad); any winding.

    Returns
    -------
    ndarray, shape (..., N)
        ``|wrap(th_i - pi)|`` in [0, pi].
    """
    return np.abs(wrap_angle(np.asarray(angles, dtype=float) - np.pi))
