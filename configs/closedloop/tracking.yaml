# Closed-loop baseline of the tracking task (agents.closedloop), tuned by
# agents.closedloop.tuning.tune_pmd; the evaluation's default controller.
task: tracking
controller: PMDSpeedController
gains:
  kp: 2.5482044875244827
  ki: 779.1567338519164
  kd: 0.0
  d_filter: 0.0
  ff: 1.3501183751220736
  integral_limit: 0.005
  v_max: 0.007632496773185064
  accel: 0.0
  microstep_length: 4.7e-10
objective: 0.0004827350148972931
untuned_gains:
  kp: 0.5
  ki: 200.0
  kd: 0.0
  d_filter: 0.0
  ff: 1.0
  integral_limit: 0.005
  v_max: 0.01
  accel: 0.0
  microstep_length: 4.7e-10
untuned_objective: 0.0006817636077533721
tuned_on:
  env_id: PiezoLegsSpeed-v0
  env_kwargs: {}
  friction: stiction
  microstep_table: delta
  episode_duration: 0.1
  tolerance: 1.0e-08
  cases:
  - T1, 0 N
  - T2, 0 N
  - T1, 2 N
  - T2, 2 N
  - T1, 4 N
  - T2, 4 N
  - T1, 6 N
  - T2, 6 N
  loads:
  - 0.0
  - 2.0
  - 4.0
  - 6.0
  seed: 0
  method: de
  budget: 50
  popsize: 5
  overshoot_weight: 1000.0
  ripple_weight: 0.0
  space:
    kp:
    - 0.01
    - 5.0
    ki:
    - 1.0
    - 20000.0
    ff:
    - 0.3
    - 2.0
    v_max:
    - 0.001
    - 0.009
  evaluations: 1021
  batches: 52
  seconds: 158.8
