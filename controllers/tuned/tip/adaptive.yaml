tuned_on: >-
  tip-realistic, tuning trials (run seed 1000, 100 trials): 10, 20 and 30 ms intervals all
  succeed in 89, failing on the same trials; the tuning family benchmarks/tip-family.yaml
  (seed 2000, 100 trials): 10 ms succeeds in 60, 20 ms in 63
command: >-
  python benchmarks/tip_levers.py --scenario benchmarks/tip-family.yaml --seed 2000
  --trials 100 --settings '{"replan_interval": 0.02}'
why: >-
  A coarser re-planning mesh for the triple: 20 ms intervals succeed as often as 10 ms and
  take a third less time (at a load of 8-9 on a 2-core machine, median 2.5 s at 10 ms,
  1.7 s at 20 ms, 1.4 s at 30 ms over 8 trials), though not yet inside the lead. The
  identification time and the lead are the DIP's (the defaults).
  docs/design/tracking_tuning.md.
values:
  replan_interval: 0.02
