"""Linear-quadratic regulators on the sampled (zero-order-hold) cart-pendulum.

Two pieces:

* :func:`finite_horizon_dlqr`, the backward Riccati recursion for a time-varying
  discrete system (python-control has no time-varying LQR);
* :func:`balance_lqr`, the infinite-horizon regulator at the upright, from
  python-control's ``dlqr``.

Why discrete: the controllers run at the environment's control period with the
force held constant in between, so the exact sampled linearisation is the system
the gains act on; a continuous Riccati ODE would be right only as dt -> 0.

The weights are continuous-time densities: the cost is

    J = sum_k (e_k' Q e_k + du_k' R du_k) dt + e_N' S_f e_N,

so ``dlqr(A_d, B_d, Q dt, R dt)`` and the gains barely change with dt.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
from scipy.linalg import expm

from dip_env.model import ChainDynamics, wrap_angle_error

__all__ = ["discretize", "finite_horizon_dlqr", "balance_lqr", "BalanceLQR"]


def discretize(A, B, dt):
    """Zero-order-hold discretisation of a linear time-invariant system.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n,) or (n, 1)
    dt : float
        Sample period (s).

    Returns
    -------
    Ad : ndarray, shape (n, n)
    Bd : ndarray, shape (n, 1)
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float).reshape(A.shape[0], -1)
    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = A
    block[:n, n:] = B
    phi = expm(block * dt)
    return phi[:n, :n], phi[:n, n:]


def finite_horizon_dlqr(Ad, Bd, Q, R, S_final):
    """Backward Riccati recursion of the time-varying discrete LQR.

    Minimises ``sum_{k<N} (x_k' Q x_k + u_k' R u_k) + x_N' S_final x_N`` subject to
    ``x_{k+1} = Ad[k] x_k + Bd[k] u_k``, with the law ``u_k = -K[k] x_k``.

    Parameters
    ----------
    Ad : ndarray, shape (N, n, n)
    Bd : ndarray, shape (N, n, m)
    Q : ndarray, shape (n, n)
        Stage state weight (already multiplied by dt if it is a density).
    R : ndarray, shape (m, m)
        Stage input weight, positive definite.
    S_final : ndarray, shape (n, n)
        Terminal cost.

    Returns
    -------
    K : ndarray, shape (N, m, n)
        Feedback gains.
    S : ndarray, shape (N + 1, n, n)
        Cost-to-go matrices, ``S[N] = S_final``; the optimal cost from x_0 is
        ``x_0' S[0] x_0``.
    """
    Ad = np.asarray(Ad, float)
    Bd = np.asarray(Bd, float)
    steps, n, _ = Ad.shape
    m = Bd.shape[2]
    Q = np.asarray(Q, float)
    R = np.asarray(R, float).reshape(m, m)
    K = np.empty((steps, m, n))
    S = np.empty((steps + 1, n, n))
    S[steps] = S_final
    for k in range(steps - 1, -1, -1):
        A, B, Sn = Ad[k], Bd[k], S[k + 1]
        SB = Sn @ B
        K[k] = np.linalg.solve(R + B.T @ SB, SB.T @ A)
        Sk = Q + A.T @ Sn @ A - A.T @ SB @ K[k]
        S[k] = 0.5 * (Sk + Sk.T)
    return K, S


@dataclass(frozen=True)
class BalanceLQR:
    """Infinite-horizon regulator about a fixed operating point.

    The law is ``u = u_eq - K @ wrap(x - x_eq)``, saturated by the caller.

    Attributes
    ----------
    K : ndarray, shape (n,)
        Gain (N per unit of state).
    S : ndarray, shape (n, n)
        Riccati solution of ``dlqr(Ad, Bd, Q dt, R dt)``; the cost-to-go of the
        linear closed loop is ``e' S e``.
    x_eq : ndarray, shape (n,)
        Operating point (the upright, cart at the centre).
    Ad, Bd : ndarray, shapes (n, n), (n, 1)
        The sampled linearisation the gain was designed on.
    dt : float
        Sample period (s).
    closed_loop_poles : ndarray, shape (n,)
        Eigenvalues of ``Ad - Bd K`` (inside the unit circle).
    """

    K: np.ndarray
    S: np.ndarray
    x_eq: np.ndarray
    Ad: np.ndarray
    Bd: np.ndarray
    dt: float
    closed_loop_poles: np.ndarray

    def __call__(self, x):
        """Force (N) for state x of shape (n,), before saturation."""
        return float(-self.K @ wrap_angle_error(np.asarray(x, float) - self.x_eq, self.x_eq.size // 2))


def balance_lqr(dynamics: ChainDynamics, Q, R, dt) -> BalanceLQR:
    """The upright balance LQR from python-control's ``dlqr``.

    Parameters
    ----------
    dynamics : ChainDynamics
        Nominal model.
    Q : ndarray, shape (n, n)
        State weight density (per second).
    R : float
        Input weight density (per second, 1/N^2).
    dt : float
        Control period (s).

    Returns
    -------
    BalanceLQR
    """
    x_eq = dynamics.upright_state.copy()
    A, B = dynamics.jacobians(x_eq, 0.0)
    Ad, Bd = discretize(A, B, dt)
    K, S, poles = control.dlqr(Ad, Bd, np.asarray(Q, float) * dt, np.atleast_2d(R) * dt)
    return BalanceLQR(K=np.asarray(K).ravel(), S=np.asarray(S), x_eq=x_eq, Ad=Ad, Bd=Bd,
                      dt=float(dt), closed_loop_poles=np.asarray(poles))
