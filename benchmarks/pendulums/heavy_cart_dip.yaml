# A two-link pendulum for the transfer start's checks (docs/guide/solving.md): not tuned,
# not searched offline. SI units.
name: heavy_cart_dip
description: cart 2 kg, rods 0.6 kg / 0.3 m and 0.3 kg / 0.6 m
source: "benchmarks/pendulums: an experiment pendulum, not tuned"
cart_mass: 2.0
link_masses: [0.6, 0.3]
com_distances: [0.15, 0.3]
joint_distances: [0.3]
inertias: [0.0045, 0.009]
joint_damping: [0.005, 0.005]
link_lengths: [0.3, 0.6]
cart_damping: 0.0
gravity: 9.81
force_limit: 60.0
track_half_length: 1.0
