# A two-link pendulum made to check the derived settings on pendulums nobody tuned
# (docs/design/derived_settings.md): not tuned, not searched offline. SI units.
name: benchtop_dip
description: bench-top DIP, cart 0.8 kg, rods 0.15 kg / 0.35 m and 0.12 kg / 0.3 m
source: "benchmarks/pendulums: a check pendulum, not tuned"
cart_mass: 0.8
link_masses: [0.15, 0.12]
com_distances: [0.175, 0.15]
joint_distances: [0.35]
inertias: [0.00153125, 0.0009]
joint_damping: [0.003, 0.003]
link_lengths: [0.35, 0.3]
force_limit: 25.0
track_half_length: 1.0
