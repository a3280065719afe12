"""
Track the swing-up in MuJoCo
============================

The benchmark's ``tvlqr`` controller, built by the catalog for the ``realistic`` scenario
(parameters off by up to 5%, friction, sensor noise, a 5 ms delay), runs one seeded episode;
the closed loop is plotted against the reference and a frame of the episode is shown.
"""

import matplotlib.pyplot as plt
import numpy as np

from dip_env.bench import load_scenario, run_trial
from dip_swingup.catalog import controller_reference, make_controller

scenario = load_scenario("realistic")
controller = make_controller("tvlqr", scenario)
reference = controller_reference("tvlqr", scenario)

record, frames = [], []
result = run_trial(controller, scenario, seed=0, trial=0, record=record, frames=frames, fps=2.0)
print(f"success {result.success}, final angle error {result.final_angle_error:.2e} rad, "
      f"J {result.effort:.2f} N^2 s, peak force {result.max_force:.1f} N")

# %%
# The link angles of the closed loop against the reference, and the applied force.
t = np.array([r[0] for r in record])
states = np.array([r[1] for r in record])
force = np.array([r[2] for r in record])
t_ref = np.linspace(0.0, reference.tf, 400)
x_ref = reference.state(t_ref)

fig, (ax_th, ax_u) = plt.subplots(2, 1, sharex=True, figsize=(6, 4.5))
for i, colour in ((1, "C0"), (2, "C1")):
    ax_th.plot(t, states[:, i], colour, label=f"th{i}")
    ax_th.plot(t_ref, x_ref[:, i], colour, ls="--", lw=0.9)
ax_th.set_ylabel("angle (rad)")
ax_th.legend(fontsize=8)
ax_u.plot(t, force)
ax_u.set_ylabel("applied force (N)")
ax_u.set_xlabel("t (s)")
fig.tight_layout()

# %%
# A frame rendered during the episode, at the end of the swing-up (frames every 0.5 s).
frame = frames[min(len(frames) - 1, int(round(reference.tf * 2.0)))]
fig, ax = plt.subplots(figsize=(6, 4.5))
ax.imshow(frame)
ax.set_axis_off()
