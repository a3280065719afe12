# A third experiment pendulum, between the light and the heavy DIP but with a heavier cart, a
# long light upper rod and a shorter track: uniform rods, com at half length, inertia
# m L^2 / 12 about the com, joint distance = the first rod's length. SI units.
name: mid_dip
description: "mid DIP on a short track: cart 1.0 kg, uniform rods 0.4 kg / 0.4 m and 0.2 kg / 0.5 m, track +-0.8 m"
source: "benchmarks/pendulums: an experiment pendulum, not tuned"
cart_mass: 1.0
link_masses: [0.4, 0.2]
com_distances: [0.2, 0.25]
joint_distances: [0.4]
inertias: [0.00533333333333333, 0.00416666666666667]
joint_damping: [0.005, 0.005]
link_lengths: [0.4, 0.5]
cart_damping: 0.0
gravity: 9.81
force_limit: 40.0
track_half_length: 0.8
