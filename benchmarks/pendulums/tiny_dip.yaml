# A two-link pendulum made to check the derived settings on pendulums nobody tuned
# (docs/design/derived_settings.md): not tuned, not searched offline. SI units.
name: tiny_dip
description: tiny DIP, cart 0.25 kg, rods 0.05 kg / 0.15 m and 0.04 kg / 0.12 m, 6 N, +-0.4 m
source: "benchmarks/pendulums: a check pendulum, not tuned"
cart_mass: 0.25
link_masses: [0.05, 0.04]
com_distances: [0.075, 0.06]
joint_distances: [0.15]
inertias: [0.00009375, 0.000048]
joint_damping: [0.0005, 0.0005]
link_lengths: [0.15, 0.12]
force_limit: 6.0
track_half_length: 0.4
