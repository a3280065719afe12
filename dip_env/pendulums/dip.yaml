# The paper's double inverted pendulum on a cart (Table 1), with l1 from Graichen,
# Treuer and Zeitz (2007), whose rig the paper copies. SI units; angles absolute.
name: dip
description: the paper's double inverted pendulum on a cart (Table 1, l1 from Graichen et al.)
source: "Optimal Swing up of Double Inverted Pendulum using Indirect Method, Table 1; Graichen, Treuer, Zeitz (2007)"
cart_mass: 0.8                    # M (kg)
link_masses: [0.853, 0.510]       # m_i (kg)
com_distances: [0.215, 0.223]     # a_i: joint i to the centre of mass of link i (m)
joint_distances: [0.323]          # l_i: joint i to joint i+1 (m)
inertias: [0.013, 0.019]          # I_i about the centre of mass (kg m^2)
joint_damping: [0.005, 0.005]     # c_i on the relative rate (N m s/rad)
link_lengths: [0.323, 0.446]      # drawn lengths (m); the last is 2 a_2 (no effect on dynamics)
cart_damping: 0.0                 # viscous cart friction (N s/m)
gravity: 9.81                     # g (m/s^2)
force_limit: 80.0                 # N: headroom above the inversion-based feedforward's 51 N peak
track_half_length: 1.0            # the cart stays in [-1, 1] m
