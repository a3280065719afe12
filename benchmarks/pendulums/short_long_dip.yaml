# A two-link pendulum made to check the derived settings on pendulums nobody tuned
# (docs/design/derived_settings.md): not tuned, not searched offline. SI units.
name: short_long_dip
description: short heavy first link (0.4 kg / 0.25 m), long light second (0.15 kg / 0.6 m), cart 1 kg, 40 N, +-1 m
source: "benchmarks/pendulums: a check pendulum, not tuned"
cart_mass: 1.0
link_masses: [0.4, 0.15]
com_distances: [0.125, 0.3]
joint_distances: [0.25]
inertias: [0.00208, 0.0045]
joint_damping: [0.003, 0.003]
link_lengths: [0.25, 0.6]
force_limit: 40.0
track_half_length: 1.0
