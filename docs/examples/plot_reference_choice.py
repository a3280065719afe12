"""
Choose the reference for robustness
===================================

A swing-up can end in several uprights (windings), and the cheapest is not always the one a
tracking controller holds best. Every scenario's default, ``winding: robust``, chooses by the
TVLQR closed loop's expected cost under the scenario's imperfections (linear covariance
propagation), confirmed by a short screening
(:func:`dip_swingup.catalog.winding_choice`). On the triple's ``tip-realistic`` it picks
(1, 1, -1), which costs 38% more effort than the cheapest, (1, 1, 1), at a 2.5 times lower
expected closed-loop cost.
"""

import matplotlib.pyplot as plt

from dip_env.bench import load_scenario
from dip_swingup.catalog import winding_choice

choice = winding_choice(load_scenario("tip-realistic"))  # the shipped record: no screening
print(choice.summary())

# %%
# Effort against the expected closed-loop cost, one point per winding whose extremal stays
# on the track; the chosen one is filled.
candidates = [c for c in choice.candidates if c.excluded is None]
fig, ax = plt.subplots(figsize=(5, 3.5))
for c in candidates:
    chosen = c.winding == choice.winding
    ax.scatter(c.cost, c.expected_cost, s=60, marker="o",
               facecolors="C0" if chosen else "none", edgecolors="C0")
    label = "(" + ", ".join(f"{w:+d}" for w in c.winding) + ")"
    if c.screened is not None:
        label += f"  screening {c.screened[0]}/{c.screened[1]}"
    ax.annotate(label, (c.cost, c.expected_cost), textcoords="offset points", xytext=(6, 4),
                fontsize=8)
ax.set_xlabel("J of the extremal (N² s)")
ax.set_ylabel("expected closed-loop cost")
ax.set_title("tip-realistic: the reference chosen for robustness", fontsize=9)
fig.tight_layout()
