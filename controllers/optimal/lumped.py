"""The equations of motion of any N-link pendulum, compiled once, its lumped parameters an input.

A controller that identifies the pendulum in mid-swing needs the identified model's
x' = f(x, u), its Jacobians along the new plan, and a prediction of the state at the
switch, all within the re-plan's lead. :class:`~dip_env.model.ChainDynamics` builds its
CasADi functions for one parameter set and evaluates them in CasADi's virtual machine;
:class:`LumpedDynamics` has the same numeric interface, but its functions take the lumped
parameters (:func:`~dip_env.model.lumped_parameters`) as an input. They are compiled to
machine code once per N and g (:func:`controllers.optimal._bvp.jit_compiled`, cached
between processes), so a new model costs nothing to build and runs several times faster.
"""

from __future__ import annotations

from functools import cached_property, lru_cache

import casadi as ca
import numpy as np

from dip_env.model import (PendulumParams, accelerations_from_terms, lumped_parameter_names,
                           lumped_parameters, lumped_terms)

from controllers.optimal._bvp import CLOCKED_OPTIMIZATION, BatchEvaluator, jit_compiled

__all__ = ["LumpedDynamics"]


@lru_cache(maxsize=16)
def _symbolic(n_links: int, gravity: float) -> ca.Function:
    """f(x, u, theta) for N links and g (m/s^2), in CasADi's SX."""
    nq = n_links + 1
    x = ca.SX.sym("x", 2 * nq)
    u = ca.SX.sym("u")
    theta = ca.SX.sym("theta", len(lumped_parameter_names(n_links)))
    D, b, h = lumped_terms(theta, x[:nq], x[nq:], float(gravity), n_links)
    return ca.Function(f"lumped_f_{n_links}links", [x, u, theta],
                       [ca.vertcat(x[nq:], accelerations_from_terms(D, b, h, u))])


@lru_cache(maxsize=16)
def _functions(n_links: int, gravity: float):
    """f(x, u, theta) and its Jacobians (A, B), compiled."""
    f = _symbolic(n_links, gravity)
    x, u, theta = f.sx_in()
    xdot = f(x, u, theta)
    jac = ca.Function(f"lumped_jac_{n_links}links", [x, u, theta],
                      [ca.jacobian(xdot, x), ca.jacobian(xdot, u)])
    return (BatchEvaluator(jit_compiled(f, CLOCKED_OPTIMIZATION)),
            BatchEvaluator(jit_compiled(jac, CLOCKED_OPTIMIZATION)))


@lru_cache(maxsize=16)
def _rk4(n_links: int, gravity: float, substeps: int) -> ca.Function:
    """RK4 over ``substeps`` steps of length h, the force given at every stage time, compiled.

    Inputs x (2(N+1),), forces (2 substeps + 1,) at the times 0, h/2, h, 3h/2, ..., and
    h (s), theta; output the state after substeps x h.
    """
    f = _symbolic(n_links, gravity)
    x0 = ca.SX.sym("x", 2 * (n_links + 1))
    forces = ca.SX.sym("forces", 2 * substeps + 1)
    h = ca.SX.sym("h")
    theta = ca.SX.sym("theta", len(lumped_parameter_names(n_links)))
    x = x0
    for i in range(substeps):
        u0, um, u1 = forces[2 * i], forces[2 * i + 1], forces[2 * i + 2]
        k1 = f(x, u0, theta)
        k2 = f(x + 0.5 * h * k1, um, theta)
        k3 = f(x + 0.5 * h * k2, um, theta)
        k4 = f(x + h * k3, u1, theta)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return BatchEvaluator(jit_compiled(ca.Function(f"lumped_rk4_{n_links}links_{substeps}",
                                                   [x0, forces, h, theta], [x]),
                                       CLOCKED_OPTIMIZATION))


class LumpedDynamics:
    """x' = f(x, u) of a pendulum, with ChainDynamics's numeric interface, compiled per N and g.

    Parameters
    ----------
    params : PendulumParams
        The model; only its lumped parameters, N and g enter (e.g. a model identified in
        mid-swing, :func:`~dip_env.model.params_from_lumped`).

    Attributes
    ----------
    params : PendulumParams
    n_dof : int
        N + 1.
    n_state : int
        2(N + 1).
    theta : ndarray, shape (3N + N(N-1)/2 + 2,)
        The lumped parameters.
    """

    def __init__(self, params: PendulumParams):
        self.params = params
        self.n_dof = params.n_dof
        self.n_state = params.n_state
        self.theta = lumped_parameters(params)
        self._gravity = float(params.gravity)
        self._f, self._jac = _functions(params.n_links, self._gravity)

    def _thetas(self, m: int) -> np.ndarray:
        return np.repeat(self.theta[:, None], m, axis=1)

    def f(self, x, u):
        """State derivative x' (vectorised), shape (2(N+1),) or (2(N+1), m).

        Parameters
        ----------
        x : ndarray, shape (2(N+1),) or (2(N+1), m)
        u : float or ndarray, shape (m,)
            Cart force (N).
        """
        x = np.asarray(x, float)
        if x.ndim == 2:
            m = x.shape[1]
            u = np.broadcast_to(np.asarray(u, float).reshape(-1), (m,))[None, :]
            return self._f(x, u, self._thetas(m))
        return self._f(x[:, None], np.array([[float(u)]]), self._thetas(1)).ravel()

    def jacobians(self, x, u):
        """A = df/dx of shape (2(N+1), 2(N+1)) and B = df/du of shape (2(N+1),) at one point."""
        A, B = self.linearisations(np.asarray(x, float)[None, :], np.array([float(u)]))
        return A[0], B[0]

    def linearisations(self, x, u):
        """A and B at many points at once.

        Parameters
        ----------
        x : ndarray, shape (m, 2(N+1))
        u : ndarray, shape (m,)

        Returns
        -------
        A : ndarray, shape (m, 2(N+1), 2(N+1))
        B : ndarray, shape (m, 2(N+1))
        """
        x = np.atleast_2d(np.asarray(x, float))
        u = np.asarray(u, float).reshape(-1)
        m, n = x.shape
        A, B = self._jac(np.ascontiguousarray(x.T), u[None, :], self._thetas(m))
        return np.asarray(A).reshape(n, m, n).transpose(1, 0, 2), np.asarray(B).T.copy()

    def rk4(self, x, forces, h: float):
        """The state after ``len(forces) // 2`` RK4 steps of length ``h``, in one compiled call.

        Parameters
        ----------
        x : ndarray, shape (2(N+1),)
            Start state.
        forces : array_like, shape (2S + 1,)
            Cart force (N) at the stage times 0, h/2, h, ..., S h of the S steps.
        h : float
            Step (s).

        Returns
        -------
        ndarray, shape (2(N+1),)
        """
        forces = np.asarray(forces, float).ravel()
        substeps = (forces.size - 1) // 2
        if forces.size != 2 * substeps + 1 or substeps < 1:
            raise ValueError(f"forces must have 2S + 1 entries (S >= 1), got {forces.size}")
        step = _rk4(self.params.n_links, self._gravity, substeps)
        return step(np.asarray(x, float)[:, None], forces[:, None], np.array([[float(h)]]),
                    self._thetas(1)).ravel()

    @cached_property
    def upright_state(self) -> np.ndarray:
        """All links upright (th_i = pi), cart at the origin, at rest; shape (2(N+1),)."""
        x = np.zeros(self.n_state)
        x[1:self.n_dof] = np.pi
        return x
