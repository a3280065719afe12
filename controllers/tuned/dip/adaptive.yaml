tuned_on: >-
  hard and hard with +-20% parameters, tuning trials (run seed 1000), 100 each: identification
  at 0.5 s succeeds in 100 of 100 on both, at 0.3, 0.4, 0.6 and 0.7 s in 90-98 of 100 on the
  latter
command: python benchmarks/ablate_adaptive.py --trials 100
why: >-
  The identification time was chosen; the lead (0.15 s) is the time the identification,
  prediction, re-plan and design may take before the switch, kept fixed in the ablation;
  the re-plan keeps replan_problem's 10 ms collocation intervals. docs/design/tracking_tuning.md.
values:
  identify_at: 0.5
  replan_lead: 0.15
  replan_interval: null
  friction_smoothing: 0.05
