# A triple pendulum of another build than the shipped one (docs/guide/solving.md): not tuned,
# not searched offline. SI units.
name: other_triple
description: a triple of another build, cart 1.3 kg, links a little longer and lighter than the shipped triple's
source: "benchmarks/pendulums: an experiment pendulum, not tuned"
cart_mass: 1.3
link_masses: [0.75, 0.8, 0.5]
com_distances: [0.22, 0.28, 0.24]
joint_distances: [0.35, 0.44]
inertias: [0.012, 0.022, 0.018]
joint_damping: [0.015, 0.015, 0.015]
link_lengths: [0.35, 0.44, 0.48]
cart_damping: 0.0
gravity: 9.81
force_limit: 100.0
track_half_length: 1.0
