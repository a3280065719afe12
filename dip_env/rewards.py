"""Smooth reward shaping in the style of ``dm_control.utils.rewards`` (without depending on it)."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["tolerance", "sigmoid_scale"]

_SIGMOIDS = ("gaussian", "quadratic", "linear")


def sigmoid_scale(sigmoid: str, value_at_margin: float) -> float:
    """The factor that makes ``sigmoid`` equal ``value_at_margin`` at distance 1.

    Raises
    ------
    ValueError
        For an unknown sigmoid or a ``value_at_margin`` outside (0, 1) (gaussian)
        or [0, 1) (quadratic, linear).
    """
    v = float(value_at_margin)
    if sigmoid == "gaussian":
        if not 0.0 < v < 1.0:
            raise ValueError(f"value_at_margin must be in (0, 1) for a gaussian, got {v}")
        return math.sqrt(-2.0 * math.log(v))
    if sigmoid in ("quadratic", "linear"):
        if not 0.0 <= v < 1.0:
            raise ValueError(f"value_at_margin must be in [0, 1) for a {sigmoid}, got {v}")
        return math.sqrt(1.0 - v) if sigmoid == "quadratic" else 1.0 - v
    raise ValueError(f"unknown sigmoid {sigmoid!r}; choose one of {_SIGMOIDS}")


def tolerance(x, bounds=(0.0, 0.0), margin=0.0, sigmoid="gaussian", value_at_margin=0.1):
    """1 inside ``bounds``, falling smoothly to ``value_at_margin`` at ``margin`` outside.

    The same function as ``dm_control.utils.rewards.tolerance`` for the sigmoids
    it names here.

    Parameters
    ----------
    x : float or ndarray
        The quantity (any unit).
    bounds : (float, float)
        Interval (lower, upper) where the result is 1; lower <= upper.
    margin : float
        Distance outside the bounds, in the unit of ``x``, at which the result is
        ``value_at_margin``; 0 gives an indicator of the bounds.
    sigmoid : {"gaussian", "quadratic", "linear"}
        Shape of the fall-off; "quadratic" and "linear" reach 0 at
        ``margin / scale`` and stay there.
    value_at_margin : float
        Result at distance ``margin`` from the bounds.

    Returns
    -------
    float or ndarray
        In [0, 1]; a float for a scalar ``x``, else an array of x's shape.
    """
    lower, upper = bounds
    if lower > upper:
        raise ValueError(f"bounds must be (lower, upper) with lower <= upper, got {bounds}")
    if margin < 0.0:
        raise ValueError(f"margin must be non-negative, got {margin}")
    scale = sigmoid_scale(sigmoid, value_at_margin)
    if isinstance(x, np.ndarray):
        distance = np.where(x < lower, lower - x, np.where(x > upper, x - upper, 0.0))
        if margin == 0.0:
            return np.where(distance == 0.0, 1.0, 0.0)
        d = distance / margin * scale
        if sigmoid == "gaussian":
            return np.exp(-0.5 * d * d)
        if sigmoid == "quadratic":
            return np.where(d < 1.0, 1.0 - d * d, 0.0)
        return np.where(d < 1.0, 1.0 - d, 0.0)
    x = float(x)
    distance = lower - x if x < lower else (x - upper if x > upper else 0.0)
    if margin == 0.0:
        return 1.0 if distance == 0.0 else 0.0
    d = distance / margin * scale
    if sigmoid == "gaussian":
        return math.exp(-0.5 * d * d)
    if sigmoid == "quadratic":
        return 1.0 - d * d if d < 1.0 else 0.0
    return 1.0 - d if d < 1.0 else 0.0
