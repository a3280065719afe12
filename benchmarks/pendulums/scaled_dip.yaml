# A two-link pendulum for the transfer start's checks (docs/guide/solving.md): not tuned,
# not searched offline. SI units.
name: scaled_dip
description: the paper's DIP scaled, lengths x1.8, masses x2.5
source: "benchmarks/pendulums: an experiment pendulum, not tuned"
cart_mass: 2.0
link_masses: [2.1325, 1.275]
com_distances: [0.387, 0.4014]
joint_distances: [0.5814]
inertias: [0.1053, 0.1539]
joint_damping: [0.005, 0.005]
link_lengths: [0.5814, 0.8028]
cart_damping: 0.0
gravity: 9.81
force_limit: 150.0
track_half_length: 1.5
