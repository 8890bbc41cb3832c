# The positioning broadcast: the broadcast state of every UAV at one control step, as flat
# arrays, published by sim_world right after the per-UAV odometry of the same step and with the
# same values (noise included). The fdi_monitor nodes observe the formation through it: one
# message a step instead of one /uavN/odom per UAV. UAV ids are 1-based.

std_msgs/Header header

# The UAVs of this step, in the order of the arrays below.
uint8[] uav_ids

# The vehicle state (x, y, psi, v, omega) of Eq. 1, world ENU frame (REP 103).
float64[] x_m
float64[] y_m
float64[] psi_rad
float64[] v_m_s
float64[] omega_rad_s

# Radio ranging (formation_core.ranging): the distance measured between UAVs range_a_ids[k] and
# range_b_ids[k] at this step, range_m[k] [m], for every pair within the radio range (the
# scenario's fdi.detect_range_m): the true distance plus seeded noise, no position fix in it.
# Empty with ranging off. A UAV whose radio is lost ranges with nobody.
uint8[] range_a_ids
uint8[] range_b_ids
float64[] range_m

# The stamp (sim time [s]) of the agent command each UAV, in the order of uav_ids, flew over the period
# that ended at this step: the setpoint stamp its autopilot reports. In lockstep it is always the step
# before; in real time a late command leaves the one before it in force, and a lost agent's last one
# stays (older than the monitors take). NaN while the UAV flies no command of its agent (before the
# first one; in lockstep, once its agent is lost). Empty: not reported (a bag
# recorded before this field existed); monitors then take the step before. The conformance index
# recomputes each UAV's command from the broadcast of this stamp (docs/design.md, "Real time: the
# command in force").
float64[] command_stamp_s
