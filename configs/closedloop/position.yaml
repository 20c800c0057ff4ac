# Closed-loop baseline of the position task (agents.closedloop), tuned by
# agents.closedloop.tuning.tune_pmd; the evaluation's default controller.
task: position
controller: PMDController
gains:
  kp: 2158.327856263339
  ki: 2593286.2580474215
  kd: 0.6165009635159158
  d_filter: 0.0
  integral_limit: 0.008
  integral_zone: 4.800034576612161e-06
  v_max: 0.005632625624470061
  a_max: 47.030645140757926
  fine_window: 1.7945850608519902e-06
  v_fine: 0.0039760310482237615
  deadband: 0.0
  microstep_length: 4.7e-10
objective: 0.033280552240781344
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
untuned_objective: 0.1388578649958611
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
    v_max:
    - 0.001
    - 0.009
  evaluations: 1041
  batches: 27
  seconds: 284.6
jog:
  jog_window: 2.0e-06
  tolerance: 5.0e-09
  fine_rate: 200000.0
  jog_rate: 19270000.0
  rearm: null
jog_note: 'JogMicrostep settings (not tuned): jog at 1.927e7 microsteps/s (94 % of
  the max rate, action 0.98: the top speed at every load and direction; faster rates
  stall the slew-limited gait) to within 2 um, microstep at 2e5 microsteps/s to within
  5 nm, stop.'
above:
  step_length: 3.018e-06
  pair_compliance: 6.146e-07
  heavy_load: 2.455
  stall_rate_slope: 1705000.0
  stall_rate_load: 1.747
  margin: 2.5e-07
  rate_gain: 3.0e-10
  tau_hover: 0.001
  hover_damping: 0.0005
  hover_floor: 0.5
  hover_band: 1.5e-07
  hover_speed: 0.0005
  stop_phase: 0.9
  wait: 0.002
  climb_microstep: 5.8e-10
  climb_rate: 409600.0
  lock_window: 1.0e-06
  drop: 2.0e-07
  tau: 0.001
  tau_up: 0.0015
  min_rate: 10000.0
  stop: 6.0e-09
  tolerance: 1.0e-08
  jog_rate: 19270000.0
above_note: 'FromAbove settings (agents.closedloop.approach; not tuned by tune_pmd):
  step_length and pair_compliance are the calibrated motor''s unloaded slow Delta step
  s0 and one pair''s compliance c, measured by agents.studies.step_length
  (results/closedloop/step_length.json); heavy_load = s0 / (2 c), where slow lifting
  stalls; stall_rate_slope and stall_rate_load: a straight line through the zeros of
  the speed curve at 3-6 N (within 0.5 %); rate_gain: the speed curve''s slope there
  (3e-10 m per microstep at 4-6 N); stop_phase 0.9, where a climb of about 0.9 um
  follows a stop at every load from 3 to 6 N (agents.studies.lift_overshoot);
  climb_microstep: the sawtooth''s rising slope, 4.74 um per cycle / 8192. margin,
  hover_floor, hover_band, hover_speed, wait and the hover''s time constants were set
  by hand on a grid of moves (1, 10, 100, 200 um, both signs, 0-6 N) that includes the
  held-out moves and loads, then checked on the validation moves (8 replicas: margin
  0.15 / 0.25 um settled 47 / 48 and 48 / 48 grid moves; wait 2 / 3 ms: 100 % of the
  validation runs alike, median 15.8 / 16.5 ms), so its held-out figures are not blind.
  tau 1 ms and tau_up 1.5 ms are the earlier approach''s, kept.'
