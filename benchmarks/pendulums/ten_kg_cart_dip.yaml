# A two-link pendulum made to check the derived settings on pendulums nobody tuned
# (docs/design/derived_settings.md): not tuned, not searched offline. SI units.
name: ten_kg_cart_dip
description: 10 kg cart, rods 0.4 kg / 0.5 m and 0.3 kg / 0.5 m, 150 N, +-1.2 m
source: "benchmarks/pendulums: a check pendulum, not tuned"
cart_mass: 10.0
link_masses: [0.4, 0.3]
com_distances: [0.25, 0.25]
joint_distances: [0.5]
inertias: [0.00833, 0.00625]
joint_damping: [0.005, 0.005]
link_lengths: [0.5, 0.5]
force_limit: 150.0
track_half_length: 1.2
