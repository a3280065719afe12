tuned_on: >-
  tip-realistic, tuning trials (run seed 1000), tvlqr-adaptive tracking the (1, 1, -1)
  swing-up of 2.5 s: 19 of the first 20 trials (the DIP's excursions: 14 of 20, at a 150 N
  force limit), 89 of the first 100; the friction-robust joint from
  benchmarks/tip_balance_friction.py (benchmarks/results/tip_balance_friction.json)
command: >-
  python benchmarks/tune_tvlqr_weights.py --scenario tip-realistic --controller
  tvlqr-adaptive --around 2 (benchmarks/results/tip_tvlqr_weights.json); python
  benchmarks/tip_balance_friction.py
why: >-
  The DIP's excursions with the angles held to 0.05 rad and the angular rates to 5 rad/s:
  the DIP's looser ones let the triple's balance wander into a joint-friction limit cycle
  near the 0.1 rad success bound and its swing drift under model error. e_thd = 2 rad/s and
  e_th = 0.03 rad did no better (19 and 18 of 20), nor did a seeded search of 16 candidates
  within a factor 2 of these (finalists 91, 90 and 86 of 100). Joint 3's friction alone
  holds the LQR's balance in a 0.06 rad cycle (joints 1 and 2: 0.004 and 0.011 rad), so the
  balance gain is made robust to joint 3's. docs/design/tracking_tuning.md.
values:
  e_th: 0.05
  e_thd: 5.0
  friction_robust_joint: 3
