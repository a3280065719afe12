# The heavy long DIP (heavy_dip.yaml) with a 100 N force limit instead of 80 N: the DIP's 80 N
# in proportion to the weight (x 1.27), to see whether the 80 N limit is what holds it back.
name: heavy_dip_100n
description: the heavy long DIP with a 100 N force limit, cart 1.5 kg, uniform rods 0.5 kg / 0.5 m and 0.75 kg / 0.75 m
source: "benchmarks/pendulums: an experiment pendulum, not tuned"
cart_mass: 1.5
link_masses: [0.5, 0.75]
com_distances: [0.25, 0.375]
joint_distances: [0.5]
inertias: [0.0104166666666667, 0.03515625]
joint_damping: [0.005, 0.005]
link_lengths: [0.5, 0.75]
cart_damping: 0.0
gravity: 9.81
force_limit: 100.0
track_half_length: 1.0
