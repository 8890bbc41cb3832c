# The paper's scenario (Sec. 6.1, Table 1), read as in docs/design.md.
# Six UAVs in equilateral triangles of side 14 m, three 90-degree clockwise turns at 50, 110 and 170 s,
# UAV 1 failing at 85 s and UAV 5 at 135 s.  Units: m, s, deg (angles), m/s.
name: paper
description: "Paper scenario: 6 UAVs, 3 turns, UAV 1 fails at 85 s and UAV 5 at 135 s"
uavs:                      # slots r_iF^0 relative to the formation centre [m] (7 sqrt 3 = 12.12435565...)
  - {id: 1, slot: [0.0, 12.12435565298214]}
  - {id: 2, slot: [-7.0, 0.0]}
  - {id: 3, slot: [7.0, 0.0]}
  - {id: 4, slot: [-14.0, -12.12435565298214]}
  - {id: 5, slot: [0.0, -12.12435565298214]}
  - {id: 6, slot: [14.0, -12.12435565298214]}
graph:
  receive_from:            # N_i: UAV i receives from these (edge j -> i); reconstructed from Eq. 26
    1: [2, 3]
    2: [1, 4]
    3: [1, 6]
    4: [2, 5]
    5: [4, 6]
    6: [3, 5]
gains: {alpha: 2.0, beta: 1.0, gamma: 1.0}   # Eq. 13: alpha on e', beta on e, gamma on neighbours' e'
vehicle:
  alpha_v_s: 0.5           # autopilot time constants of Eq. 1 [s] (not given in the paper)
  alpha_w_s: 0.5
  d_m: 0.5                 # output point offset of Eq. 3 [m] (not given in the paper)
  v_c_max_m_s: 5.0         # Table 1
  omega_c_max_rad_s: 1.0   # Table 1
timing:
  control_period_s: 0.05   # 20 Hz control with zero-order hold
  physics_substeps: 4      # RK4 steps per control period
formation:
  speed_m_s: 2.0           # v_F^d = 2 R(Theta) [0, 1]
  centre0: [0.0, 0.0]
  turns:                   # pi/2 at pi/15 rad/s (12 deg/s): 7.5 s each
    - {start_s: 50.0, angle_deg: 90.0, rate_deg_s: 12.0}
    - {start_s: 110.0, angle_deg: 90.0, rate_deg_s: 12.0}
    - {start_s: 170.0, angle_deg: 90.0, rate_deg_s: 12.0}
initial: {heading_deg: 90.0, speed_m_s: 2.0}   # heading north, flying at formation speed
failures:
  - {uav: 1, time_s: 85.0, kind: stop}
  - {uav: 5, time_s: 135.0, kind: stop}
fdi:
  enabled: true
  method: conformance      # conformance (default) | residual (a twin of the formation) | paper (Eq. 26 to 29)
  buffer_s: 5.0            # T_buffer
  detect_range_m: 20.0     # R of Eq. 32
  threshold_model: scheduled   # scheduled (default) | paper (Eq. 28/29 with T_min = 0)
  settle_s: 10.0           # the turn phase falls back to 0 over this time after a turn
  thresholds_file: paper.thresholds.yaml   # written by `scripts/formation calibrate paper`
  paper_variable: {4: speed, 6: speed}     # Table 2: the wingmen's Eq. 29 uses speed, the others heading
  ranging_threshold_m: 1.0 # a fix the radio ranges put this far off for buffer_s is isolated (sensor_bias)
ranging:                   # radio ranging between the UAVs within detect_range_m (the true distances)
  enabled: true
  sigma_m: 0.1             # noise of one range [m]
  period_s: null           # a round of ranges every control step; or every this many seconds (0.05 s multiples)
noise:
  position_sigma_m: 0.0    # standard deviation of the noise on every observed position [m]
  seed: 1
duration_s: 220.0
