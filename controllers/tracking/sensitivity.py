"""How far a TVLQR-tracked swing-up strays under model error and noise, by linear covariance
propagation.

The tracking error e_k = x_k - x_ref[k] of a TVLQR design obeys, to first order,

    e_{k+1} = (A_k - B_k K_k) e_k + G_k dp + c_k - B_k K_k v_k + B_k w_k,

with the relative parameter errors dp (static within a trial; each physical parameter drawn
uniformly within +-spread, so of variance spread^2 / 3), the Coulomb friction the model does
not have as a bias c_k (cart and joints, signed by the reference's rates), the measurement
noise v_k and the force noise w_k. G_k = dt df/dp along the reference. Propagating the mean
and covariance of [e, dp] from the start's spread gives the expected LQR cost of the
closed loop,

    E[ sum_k (e_k' Q e_k + R du_k^2) dt + e_K' S_K e_K ],    du_k = -K_k (e_k + v_k),

in the design's own weights: its tracking part and its hand-over part (the balance LQR's
cost-to-go of the error at t_f). A smaller value means the same imperfections leave the
closed loop closer to its reference: the references of one pendulum, designed with the same
weights, compare by it. Delay, actuator lag and pushes are not in it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dip_env.model import ChainDynamics, PendulumParams

from controllers.optimal.lumped import LumpedDynamics

__all__ = ["Imperfections", "Sensitivity", "closed_loop_sensitivity"]

#: Relative step of the parameters' finite differences.
_PARAMETER_STEP = 1e-6


@dataclass(frozen=True)
class Imperfections:
    """What the closed loop meets that its design does not know (all at their typical level).

    Attributes
    ----------
    param_spread : float
        Each physical parameter within +-spread of nominal (relative), independently.
    cart_friction : float
        Cart Coulomb friction (N).
    joint_friction : float
        Coulomb friction of each joint (N m).
    position_std : tuple of float
        Measurement noise std of the cart position (m) and of each angle (rad).
    rate_std : tuple of float
        Measurement noise std of the cart rate (m/s) and of each angular rate (rad/s).
    force_std : float
        Force noise std (N) per control period.
    start_half_width : float
        Half-width of the uniform start error of every state entry.
    """

    param_spread: float = 0.0
    cart_friction: float = 0.0
    joint_friction: float = 0.0
    position_std: tuple = (0.0, 0.0)
    rate_std: tuple = (0.0, 0.0)
    force_std: float = 0.0
    start_half_width: float = 0.0

    def __post_init__(self):
        for name in ("param_spread", "cart_friction", "joint_friction", "force_std",
                     "start_half_width"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"Imperfections.{name} must be finite and >= 0, got {value!r}")
        for name in ("position_std", "rate_std"):
            value = tuple(float(v) for v in np.ravel(getattr(self, name)))
            if len(value) != 2 or not all(np.isfinite(v) and v >= 0 for v in value):
                raise ValueError(f"Imperfections.{name} must be two finite stds >= 0 (cart, "
                                 f"angles), got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)


@dataclass(frozen=True)
class Sensitivity:
    """The expected closed-loop cost of a design under imperfections, and where it strays.

    Attributes
    ----------
    expected_cost : float
        ``tracking_cost + handover_cost``: the design's LQR objective in expectation.
    tracking_cost : float
        E[sum_k (e_k' Q e_k + R du_k^2) dt] over the swing.
    handover_cost : float
        E[e_K' S_K e_K], the balance LQR's cost-to-go of the error at t_f.
    final_angle_std : ndarray, shape (N,)
        RMS error (rad) of each angle at t_f, mean included.
    peak_angle_std : float
        Largest RMS angle error (rad) over the swing.
    """

    expected_cost: float
    tracking_cost: float
    handover_cost: float
    final_angle_std: np.ndarray
    peak_angle_std: float


def closed_loop_sensitivity(design, params: PendulumParams,
                            imperfections: Imperfections) -> Sensitivity:
    """The expected LQR cost of a TVLQR design's closed loop under imperfections.

    Parameters
    ----------
    design : controllers.tracking.tvlqr.TVLQRResult
        The design (its reference, gains, sampled linearisation, Q, R, S).
    params : PendulumParams
        The pendulum it was designed for.
    imperfections : Imperfections
        Their typical levels.

    Returns
    -------
    Sensitivity
    """
    dt, steps = float(design.dt), design.steps
    n = design.Ad.shape[1]
    nq = n // 2
    x, u = np.asarray(design.x_ref[:-1]), np.asarray(design.u_ref, float)
    f0 = LumpedDynamics(params).f(x.T, u)
    symbols = sorted(params.symbols())
    G = np.stack([(LumpedDynamics(params.scaled(**{s: 1.0 + _PARAMETER_STEP})).f(x.T, u) - f0).T
                  * (dt / _PARAMETER_STEP) for s in symbols], axis=2)   # (steps, n, p)
    p = len(symbols)
    bias = _friction_bias(params, x, dt, imperfections)
    pos, rate = imperfections.position_std, imperfections.rate_std
    noise = np.diag([pos[0] ** 2] + [pos[1] ** 2] * (nq - 1)
                    + [rate[0] ** 2] + [rate[1] ** 2] * (nq - 1))
    mean = np.zeros(n + p)
    cov = np.zeros((n + p, n + p))
    cov[n:, n:] = np.eye(p) * imperfections.param_spread ** 2 / 3.0
    cov[:n, :n] = np.eye(n) * imperfections.start_half_width ** 2 / 3.0
    Q, R = np.asarray(design.Q), float(np.squeeze(design.R))
    transition = np.eye(n + p)
    tracking, peak = 0.0, 0.0
    for k in range(steps):
        B = np.asarray(design.Bd[k]).reshape(n, 1)
        gain = np.asarray(design.K[k]).reshape(1, n)
        second = cov[:n, :n] + np.outer(mean[:n], mean[:n])
        tracking += (np.trace(Q @ second) + R * (gain @ (second + noise) @ gain.T).item()) * dt
        peak = max(peak, float(np.sqrt(np.max(np.diag(second)[1:nq]))))
        transition[:n, :n] = design.Ad[k] - B @ gain
        transition[:n, n:] = G[k]
        BK = B @ gain
        mean = transition @ mean
        mean[:n] += bias[k]
        cov = transition @ cov @ transition.T
        cov[:n, :n] += BK @ noise @ BK.T + (B @ B.T) * imperfections.force_std ** 2
    second = cov[:n, :n] + np.outer(mean[:n], mean[:n])
    handover = float(np.trace(np.asarray(design.S[-1]) @ second))
    return Sensitivity(expected_cost=tracking + handover, tracking_cost=tracking,
                       handover_cost=handover,
                       final_angle_std=np.sqrt(np.diag(second)[1:nq]), peak_angle_std=peak)


def _friction_bias(params: PendulumParams, x: np.ndarray, dt: float,
                   imperfections: Imperfections) -> np.ndarray:
    """c_k: the state change per period (shape (steps, n)) that Coulomb friction the model
    does not have causes along the reference, signed by its rates (smoothed over 1% of the
    largest rate, as the sign of a rate that crosses zero is not known)."""
    steps, n = x.shape
    nq = n // 2
    if imperfections.cart_friction == 0 and imperfections.joint_friction == 0:
        return np.zeros((steps, n))
    chain = ChainDynamics(params)
    rates = x[:, nq:]
    relative = np.concatenate([rates[:, 1:2], np.diff(rates[:, 1:], axis=1)], axis=1)
    cart_sign = np.tanh(rates[:, 0] / (0.01 * max(np.abs(rates[:, 0]).max(), 1e-9)))
    joint_sign = np.tanh(relative / (0.01 * np.maximum(np.abs(relative).max(axis=0), 1e-9)))
    bias = np.zeros((steps, n))
    for k in range(steps):
        forces = np.zeros(nq)
        forces[0] = -imperfections.cart_friction * cart_sign[k]
        torque = imperfections.joint_friction * joint_sign[k]
        forces[1:] -= torque                 # joint i on link i
        forces[1:-1] += torque[1:]           # its reaction on link i - 1
        D, _, _ = chain.terms(x[k])
        bias[k, nq:] = dt * np.linalg.solve(D, forces)
    return bias
