tuned_on: >-
  Tuning trials of the lab, harsh, realistic and hard families (run seeds 1000-5000, disjoint
  from the benchmark's seed 0), on the paper's reference; the counts are in
  docs/design/rig_tuning.md.
command: python benchmarks/ablate_rig.py --trials 100 --jobs 2 --seeds 1000 2000
why: >-
  Two re-plans, the second at 1.1 s (1.0 s lost lab trials with the push at 0.6-1.2 s, 1.2 s
  helped harsh less); a lead of 0.25 s covers the mid-swing computation on a loaded 2-core
  machine; fitting a 50 ms push took lab from 178 to 200 of 200; the observer's 100 N/sqrt(s)
  between a friction limit cycle (30) and encoder noise in the force (300). After t_f the
  balance is designed with the delay and the lag and the filter told of the lag (without it
  lab lost 13 of 48), with the design's excursions but the link rates weighted apart (link 1's
  rate is what fails harsh), and a quieter filter (5 instead of 30 m/s^2). A 10 N dither at
  50 Hz ends the joint-friction limit cycle (9, 12, 14 N did worse on harsh). The balance's
  delay identified 0.25 s after t_f, lengthened only for a mismatch of 2 periods or more
  (harsh 369 -> 378 of 400, lab with 0-20 ms of delay 31 -> 46 of 50).
values:
  replan:
    identify_at: [0.5, 1.1]
    lead: 0.25
    push_duration: 0.05
  estimation:
    disturbance_std: 100.0
  balance:
    actuator: true
    filter_lag: true
    excursions: {e_x: 0.4311, e_th: 0.1488, e_xd: 0.2307, e_thd: [0.25, 0.7], u: 2.2144}
    accel_std: 5.0
    delay: identified
    delay_after: 0.25
    delay_mismatch: 2
  dither:
    amplitude: 10.0
    period: 4
