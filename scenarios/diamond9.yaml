# Not the paper's: nine UAVs in a diamond 10 m apart, a left then a right turn, two failures of
# different kinds (UAV 5 stops; UAV 8's actuators freeze during the second turn).
name: diamond9
description: "Nine UAVs in a diamond, a 60-degree left and a 120-degree right turn, UAV 5 stops at 60 s, UAV 8 freezes at 104 s"
uavs:
  - {id: 1, slot: [0.0, 20.0]}
  - {id: 2, slot: [-10.0, 10.0]}
  - {id: 3, slot: [10.0, 10.0]}
  - {id: 4, slot: [-20.0, 0.0]}
  - {id: 5, slot: [0.0, 0.0]}
  - {id: 6, slot: [20.0, 0.0]}
  - {id: 7, slot: [-10.0, -10.0]}
  - {id: 8, slot: [10.0, -10.0]}
  - {id: 9, slot: [0.0, -20.0]}
graph:
  receive_from:
    1: [2, 3]
    2: [1, 4]
    3: [1, 6]
    4: [2, 7]
    5: [3, 7]
    6: [3, 8]
    7: [4, 9]
    8: [6, 9]
    9: [7, 8]
gains: {alpha: 2.0, beta: 1.0, gamma: 1.0}
vehicle: {alpha_v_s: 0.5, alpha_w_s: 0.5, d_m: 0.5, v_c_max_m_s: 5.0, omega_c_max_rad_s: 1.0}
timing: {control_period_s: 0.05, physics_substeps: 4}
formation:
  speed_m_s: 2.0
  centre0: [0.0, 0.0]
  turns:
    - {start_s: 40.0, angle_deg: -60.0, rate_deg_s: 10.0}    # negative: counter-clockwise (left)
    - {start_s: 100.0, angle_deg: 120.0, rate_deg_s: 10.0}
initial: {heading_deg: 90.0, speed_m_s: 2.0}
failures:
  - {uav: 5, time_s: 60.0, kind: stop}
  - {uav: 8, time_s: 104.0, kind: freeze}
fdi:
  enabled: true
  method: conformance
  buffer_s: 5.0
  detect_range_m: 25.0
  threshold_model: scheduled
  settle_s: 10.0
  thresholds_file: diamond9.thresholds.yaml
noise: {position_sigma_m: 0.0, seed: 7}
duration_s: 160.0
