"""
Solve the swing-up and plot it
==============================

The minimum-effort swing-up of the paper's double pendulum in 2.2 s, from
:func:`controllers.optimal.swingup.solve`: by default it solves every winding of the upright end
state and returns the cheapest extremal, checked to be a minimum.
"""

import matplotlib.pyplot as plt
import numpy as np

from controllers.optimal.swingup import solve

trajectory = solve(2.2)
print(f"J = {trajectory.cost:.4f} N^2 s, method {trajectory.method}, "
      f"peak force {trajectory.max_force:.1f} N, cart range {trajectory.cart_range:.3f} m")

# %%
# The optimal force u*(t) and the absolute link angles (pi is upright; the cheapest winding
# brings link 2 up the other way round, to -pi).
t = np.linspace(0.0, trajectory.tf, 400)
x = trajectory.state(t)
u = trajectory.control(t)

fig, (ax_u, ax_th) = plt.subplots(2, 1, sharex=True, figsize=(6, 4.5))
ax_u.plot(t, u)
ax_u.set_ylabel("u (N)")
ax_th.plot(t, x[:, 1], label="th1")
ax_th.plot(t, x[:, 2], label="th2")
ax_th.axhline(np.pi, color="0.7", lw=0.8)
ax_th.axhline(-np.pi, color="0.7", lw=0.8)
ax_th.set_ylabel("angle (rad)")
ax_th.set_xlabel("t (s)")
ax_th.legend(fontsize=8)
fig.tight_layout()
