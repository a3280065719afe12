# A two-link pendulum for the transfer start's checks (docs/guide/solving.md): not tuned,
# not searched offline. SI units.
name: stubby_dip
description: cart 0.6 kg, uniform rods 0.4 kg / 0.25 m and 0.3 kg / 0.35 m
source: "benchmarks/pendulums: an experiment pendulum, not tuned"
cart_mass: 0.6
link_masses: [0.4, 0.3]
com_distances: [0.125, 0.175]
joint_distances: [0.25]
inertias: [0.00208333, 0.0030625]
joint_damping: [0.005, 0.005]
link_lengths: [0.25, 0.35]
cart_damping: 0.0
gravity: 9.81
force_limit: 40.0
track_half_length: 0.8
