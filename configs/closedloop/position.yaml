# Closed-loop baseline of the position task (agents.closedloop), tuned by
# agents.closedloop.tuning.tune_pmd; the evaluation's default controller.
task: position
controller: PMDController
gains:
  kp: 1932.1056418715423
  ki: 1939158.8923908449
  kd: 0.6922057318636391
  d_filter: 0.0
  integral_limit: 0.008
  integral_zone: 5.226652303673762e-06
  v_max: 0.01
  a_max: 130.31980460296296
  fine_window: 2.7181933786593215e-06
  v_fine: 0.0010638537874994552
  deadband: 0.0
  microstep_length: 4.7e-10
objective: 0.021457460156391328
untuned_gains:
  kp: 200.0
  ki: 2000.0
  kd: 0.0
  d_filter: 0.0
  integral_limit: 0.008
  integral_zone: 5.0e-06
  v_max: 0.01
  a_max: 2.0
  fine_window: 2.0e-07
  v_fine: 5.0e-05
  deadband: 0.0
  microstep_length: 4.7e-10
untuned_objective: 0.13839774090030088
tuned_on:
  env_id: PiezoLegsPosition-v0
  env_kwargs: {}
  friction: stiction
  microstep_table: delta
  episode_duration: 0.08
  tolerance: 1.0e-08
  cases:
  - lift 3 um, 0 N
  - lower 3 um, 0 N
  - lift 30 um, 0 N
  - lower 30 um, 0 N
  - lift 150 um, 0 N
  - lower 150 um, 0 N
  - lift 3 um, 2 N
  - lower 3 um, 2 N
  - lift 30 um, 2 N
  - lower 30 um, 2 N
  - lift 150 um, 2 N
  - lower 150 um, 2 N
  - lift 3 um, 4 N
  - lower 3 um, 4 N
  - lift 30 um, 4 N
  - lower 30 um, 4 N
  - lift 150 um, 4 N
  - lower 150 um, 4 N
  - lift 3 um, 6 N
  - lower 3 um, 6 N
  - lift 30 um, 6 N
  - lower 30 um, 6 N
  - lift 150 um, 6 N
  - lower 150 um, 6 N
  loads:
  - 0.0
  - 2.0
  - 4.0
  - 6.0
  seed: 0
  method: de
  budget: 25
  popsize: 5
  overshoot_weight: 1000.0
  ripple_weight: 0.0
  space:
    kp:
    - 300.0
    - 8000.0
    ki:
    - 10000.0
    - 10000000.0
    kd:
    - 0.0
    - 1.0
    a_max:
    - 0.3
    - 1000.0
    v_fine:
    - 1.0e-05
    - 0.005
    fine_window:
    - 1.0e-08
    - 5.0e-06
    integral_zone:
    - 3.0e-07
    - 5.0e-05
  evaluations: 911
  batches: 27
  seconds: 104.6
jog:
  jog_window: 2.0e-06
  tolerance: 5.0e-09
  fine_rate: 200000.0
  rearm: null
jog_note: 'JogMicrostep settings (not tuned): jog at the max rate to within 2 um,
  microstep at 2e5 microsteps/s to within 5 nm, stop.'
