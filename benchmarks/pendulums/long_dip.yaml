# A two-link pendulum for the transfer start's checks (docs/guide/solving.md): not tuned,
# not searched offline. SI units.
name: long_dip
description: cart 1 kg, uniform rods 0.3 kg / 0.6 m and 0.2 kg / 0.6 m
source: "benchmarks/pendulums: an experiment pendulum, not tuned"
cart_mass: 1.0
link_masses: [0.3, 0.2]
com_distances: [0.3, 0.3]
joint_distances: [0.6]
inertias: [0.009, 0.006]
joint_damping: [0.005, 0.005]
link_lengths: [0.6, 0.6]
cart_damping: 0.0
gravity: 9.81
force_limit: 50.0
track_half_length: 1.2
