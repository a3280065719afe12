# The triple pendulum of the TU Ilmenau rig: Jahn, Watermann, Reger, "On the design of
# stable periodic orbits of a triple pendulum on a cart with experimental validation",
# Automatica 2021 (parameters from the authors' published notebook). SI units; angles
# absolute, as everywhere in this package.
#
# Their cart is driven through a speed-controlled motor, so its input is the cart
# acceleration and its mass is not published: here the cart is force-driven with an
# assumed M = 1.0 kg.
name: tip
description: triple pendulum on a cart (Jahn, Watermann, Reger 2021), force-driven cart of an assumed 1 kg
source: "Jahn, Watermann, Reger, Automatica 2021; the authors' published notebook"
cart_mass: 1.0                         # M (kg): assumed, not published
link_masses: [0.870, 0.928, 0.552]     # m_i (kg)
com_distances: [0.209, 0.270, 0.224]   # a_i: joint i to the centre of mass of link i (m)
joint_distances: [0.323, 0.418]        # l_i: joint i to joint i+1 (m)
inertias: [0.013, 0.024, 0.019]        # J_i about the centre of mass (kg m^2)
joint_damping: [0.015, 0.015, 0.015]   # d_i on the relative rate (N m s/rad)
link_lengths: [0.323, 0.418, 0.448]    # drawn lengths (m); the last is 2 a_3 (no effect on dynamics)
cart_damping: 0.0                      # viscous cart friction (N s/m)
gravity: 9.81                          # g (m/s^2)
# Force limit: what the swing-ups need, with headroom (as the DIP's 80 N over its 51 N
# inversion-based peak). The minimum-effort swing-ups that stay on the track need at most
# 53 N from t_f = 2.0 s up (benchmarks/results/tip_swingups.json: 39 N for the
# cheapest, winding (1, 1, 1), at 2.0 s; 53 N for (1, -1, -1)); tracking them under
# tip-realistic's model error, friction and noise, the successful closed loops peaked at
# 68 N. 100 N is 1.9 times the first and 1.5 times the second. The inversion-based
# trajectories of the triple (Graichen's four free parameters) need 113-275 N at
# 2.1-2.5 s and are not what the limit is sized for.
force_limit: 100.0                     # N
track_half_length: 1.0                 # the cart stays in [-1, 1] m
