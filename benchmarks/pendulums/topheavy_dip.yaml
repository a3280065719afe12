# A two-link pendulum made to check the derived settings on pendulums nobody tuned
# (docs/design/derived_settings.md): not tuned, not searched offline. SI units.
name: topheavy_dip
description: top-heavy DIP, cart 2 kg, uniform rods 0.3 kg / 0.6 m and 0.6 kg / 0.4 m
source: "benchmarks/pendulums: a check pendulum, not tuned"
cart_mass: 2.0
link_masses: [0.3, 0.6]
com_distances: [0.3, 0.2]
joint_distances: [0.6]
inertias: [0.009, 0.008]
joint_damping: [0.005, 0.005]
link_lengths: [0.6, 0.4]
force_limit: 60.0
track_half_length: 0.8
