# A light bench-top double pendulum (the issue's): uniform rods, com at half length, inertia
# m L^2 / 12 about the com, joint distance = the first rod's length. SI units.
name: light_dip
description: light bench-top DIP, cart 0.5 kg, uniform rods 0.2 kg / 0.3 m and 0.1 kg / 0.25 m
source: "benchmarks/pendulums: an experiment pendulum, not tuned"
cart_mass: 0.5
link_masses: [0.2, 0.1]
com_distances: [0.15, 0.125]
joint_distances: [0.3]
inertias: [0.0015, 0.000520833333333333]
joint_damping: [0.005, 0.005]
link_lengths: [0.3, 0.25]
cart_damping: 0.0
gravity: 9.81
force_limit: 20.0
track_half_length: 1.0
