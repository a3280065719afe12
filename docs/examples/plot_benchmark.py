"""
A 10-trial robustness benchmark
===============================

Ten seeded trials of ``tvlqr`` on ``realistic`` through the benchmark harness
(:mod:`dip_env.bench`): trial i resets the environment with seed ``0 + i`` and draws its own
parameter errors, so every controller meets the same pendulums. ``dip-swingup robustness``
runs the same trials from the command line.
"""

import matplotlib.pyplot as plt
import numpy as np

from dip_env.bench import load_scenario, run_trials, summarise
from dip_swingup.catalog import make_controller

scenario = load_scenario("realistic")
controller = make_controller("tvlqr", scenario)
results = run_trials(controller, scenario, trials=10, seed=0)
summary = summarise(results)
print(f"{summary['successes']}/{summary['trials']} successes, Wilson 95% interval "
      f"[{summary['ci_low']:.3f}, {summary['ci_high']:.3f}], mean J {summary['J_mean']:.1f} N^2 s")

# %%
# Per trial: the effort of the applied force and the residual angle error over the success
# window.
trials = np.arange(len(results))
fig, (ax_j, ax_res) = plt.subplots(2, 1, sharex=True, figsize=(6, 4.5))
ax_j.bar(trials, [r.effort for r in results],
         color=["C2" if r.success else "C3" for r in results])
ax_j.set_ylabel("J (N^2 s)")
ax_res.bar(trials, [r.residual_rms for r in results])
ax_res.set_ylabel("residual (rad)")
ax_res.set_xlabel("trial")
fig.tight_layout()
