tuned_on: >-
  hard, tuning trials (run seed 1000, disjoint from the benchmark's seed 0), plain tvlqr on
  the paper's 2.2 s reference: 70 candidates drawn log-uniformly (search seed 2) scored on 32
  trials each, the best 6 on 120; these excursions won with 97 of 120
  (benchmarks/results/tvlqr_weights.json)
command: >-
  python benchmarks/tune_tvlqr_weights.py --winding paper --candidates 70 --trials 32
  --finalists 6 --final-trials 120 --seed 2 --json benchmarks/results/tvlqr_weights.json
why: >-
  Bryson's rule with excursions found by random search over wide ranges (the first,
  hand-picked ones are kept as tvlqr-initial). The DIP balances without a friction-robust
  gain: its rig controller breaks the joint-friction cycle with a dither.
  docs/design/tracking_tuning.md.
values:
  e_x: 0.4311
  e_th: 0.1488
  e_xd: 0.2307
  e_thd: 18.1308
  u: 2.2144
  friction_robust_joint: null
