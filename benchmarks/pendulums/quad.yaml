# A four-link pendulum (the issue's): the shipped triple (dip_env/pendulums/tip.yaml) with a
# fourth uniform link of 0.3 kg and 0.3 m (com at half length, inertia m L^2 / 12). No shipped
# pendulum has four links, so solve has only the cold starts. SI units.
name: quad
description: the shipped triple with a fourth uniform link of 0.3 kg and 0.3 m
source: "benchmarks/pendulums: an experiment pendulum, not tuned"
cart_mass: 1.0
link_masses: [0.870, 0.928, 0.552, 0.3]
com_distances: [0.209, 0.270, 0.224, 0.15]
joint_distances: [0.323, 0.418, 0.448]
inertias: [0.013, 0.024, 0.019, 0.00225]
joint_damping: [0.015, 0.015, 0.015, 0.015]
link_lengths: [0.323, 0.418, 0.448, 0.3]
cart_damping: 0.0
gravity: 9.81
force_limit: 100.0
track_half_length: 1.0
