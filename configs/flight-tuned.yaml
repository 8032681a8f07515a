# configs/flight-tuned.yaml: configs/flight.yaml with the gains found by `offboard tune` (issue 6).
# Produced by (budget = single-vehicle simulations spent by the search; 2000 + 128 held-out):
# command: offboard tune --config configs/flight.yaml --method pso --budget 2000 --seed 1 --out tune-out
# method pso, seed 1, budget 2000 sims (2000 used), objective 'worst' (torque weight 0.001), search batch 16 members
# objective on the search batch: baseline 0.0250426, best 0.0102021
# held-out batch (64 members, seed 1000004): baseline 0.0420614, best 0.010031 (76.2 % lower)
# acceptance objective = worst pos_rms_3d_m + 0.001 x worst roll/pitch torque_tv_nm_s over the batch
# changed keys: position_controller.eps=0.0358178; position_controller.rbf.gamma=31.4381; attitude_controller.eps=0.0708232; attitude_controller.rbf.gamma=81.825; position_controller.alpha=[1.85643, 1.85643, 2.63951]; position_controller.beta=[0.773547, 0.773547, 0.669625]; position_controller.c1=[6.49122, 6.49122, 8.58563]; position_controller.c2=[0.220026, 0.220026, 0.733982]; attitude_controller.alpha=[8.58681, 8.58681, 16.1492]; attitude_controller.beta=[0.574028, 0.574028, 0.52676]; attitude_controller.c1=[28.629, 28.629, 60.3029]; attitude_controller.c2=[1.7011, 1.7011, 4.50642]
# held-out detail: worst pos_rms_3d_m 0.03031 -> 0.00515 m, worst roll/pitch torque_tv_nm_s 11.76 -> 4.88 N m/s, 0 diverged
# Reproduced bit for bit by the compiled backend (plant_sitl.batch_jit): same search, same values.
# Searched before issue 15 gave the PSO reflecting walls (it clipped particles onto the unit
# cube's walls, where the swarm stalled): the same command now searches differently. The
# held-out figures above are checked by tests/batch/test_tune.py.
# Every other key is flight.yaml's (see its comments for the departures from the paper); this
# file is the full effective configuration written by offboard.config.dump_config.
vehicle:
  mass_kg: 0.74
  inertia_kg_m2: [0.004, 0.004, 0.0084]
  rotor_inertia_kg_m2: 2.8385e-05
  arm_length_m: 0.2
  drag_lin_n_s_m: [0.0005567, 0.0005567, 0.0005567]
  drag_ang_n_s_rad: [0.0005567, 0.0005567, 0.0005567]
  thrust_coeff: 1.0
  torque_coeff: 1.0
  gravity_m_s2: 9.81
  rotor_thrust_max_n: 3.6297
  rotor_thrust_min_n: 0.0
  thrust_model: {kind: hover, hover_thrust_norm: 0.5}
plant:
  mass_kg: 0.74
  inertia_kg_m2: [0.004, 0.004, 0.0084]
  rotor_inertia_kg_m2: 2.8385e-05
  arm_length_m: 0.2
  drag_lin_n_s_m: [0.0005567, 0.0005567, 0.0005567]
  drag_ang_n_s_rad: [0.0005567, 0.0005567, 0.0005567]
  thrust_coeff: 1.0
  torque_coeff: 1.0
  gravity_m_s2: 9.81
  rotor_thrust_max_n: 3.6297
  rotor_thrust_min_n: 0.0
  thrust_model: {kind: hover, hover_thrust_norm: 0.5}
  mass_scale: 1.0
  inertia_scale: 1.0
  drag_scale: 1.0
position_controller:
  alpha: [1.85643, 1.85643, 2.63951]
  beta: [0.773547, 0.773547, 0.669625]
  c1: [6.49122, 6.49122, 8.58563]
  c2: [0.220026, 0.220026, 0.733982]
  switching: sat
  eps: 0.0358178
  e_min: 0.001
  literal_signs: false
  rate_hz: 100.0
  rbf:
    nodes: 5
    width: 0.5
    centre_range: [-2.0, 2.0]
    input: errors
    input_scale: [0.25, 1.0]
    gamma: 31.4381
    leakage: 0.0
    e_modification: 0.0
    weight_bound: 3.0
    freeze_when_saturated: true
  tilt_max_rad: 0.5
  thrust_min_n: 0.5
  thrust_max_n: 12.0
  thrust_xy_margin_n: 3.0
attitude_controller:
  alpha: [8.58681, 8.58681, 16.1492]
  beta: [0.574028, 0.574028, 0.52676]
  c1: [28.629, 28.629, 60.3029]
  c2: [1.7011, 1.7011, 4.50642]
  switching: sat
  eps: 0.0708232
  e_min: 0.001
  literal_signs: false
  rate_hz: 500.0
  rbf:
    nodes: 7
    width: 0.5
    centre_range: [-3.0, 3.0]
    input: errors
    input_scale: [0.05, 0.5]
    gamma: 81.825
    leakage: 0.0
    e_modification: 0.0
    weight_bound: 5.0
    freeze_when_saturated: true
  command_filter_rad_s: 200.0
  torque_max_nm: [0.3, 0.3, 0.2]
baselines:
  linear_smc_lambda_position: [2.0, 2.0, 2.0]
  linear_smc_lambda_attitude: [15.0, 15.0, 15.0]
  ntsm_beta_position: [1.7, 1.7, 1.7]
  ntsm_beta_attitude: [1.7, 1.7, 1.7]
  ntsm_p_over_q: 1.6666666666666667
  attitude_reference_accel_feedforward: true
  px4_cascade: {MPC_XY_P: 0.95, MPC_Z_P: 1.0, MPC_XY_VEL_P_ACC: 1.8, MPC_XY_VEL_I_ACC: 0.4,
    MPC_XY_VEL_D_ACC: 0.2, MPC_Z_VEL_P_ACC: 4.0, MPC_Z_VEL_I_ACC: 2.0, MPC_Z_VEL_D_ACC: 0.0,
    MPC_XY_VEL_MAX: 12.0, MPC_Z_VEL_MAX_UP: 3.0, MPC_Z_VEL_MAX_DN: 1.5, MPC_TILTMAX_AIR: 45.0,
    MPC_THR_MIN: 0.12, MPC_THR_MAX: 1.0, MPC_THR_XY_MARG: 0.3, MC_ROLL_P: 6.5, MC_PITCH_P: 6.5,
    MC_YAW_P: 2.8, MC_ROLLRATE_P: 0.15, MC_ROLLRATE_I: 0.2, MC_ROLLRATE_D: 0.003,
    MC_PITCHRATE_P: 0.15, MC_PITCHRATE_I: 0.2, MC_PITCHRATE_D: 0.003, MC_YAWRATE_P: 0.2,
    MC_YAWRATE_I: 0.1, MC_YAWRATE_D: 0.0, MC_RR_INT_LIM: 0.3, MC_PR_INT_LIM: 0.3,
    MC_YR_INT_LIM: 0.3, MC_ROLLRATE_MAX: 220.0, MC_PITCHRATE_MAX: 220.0, MC_YAWRATE_MAX: 200.0}
scenario:
  trajectory:
    name: paper
    yaw_rad: 0.0
    hover:
      position_m: [0.0, 0.0, 2.0]
    step:
      start_m: [0.0, 0.0, 2.0]
      end_m: [1.0, 0.0, 2.0]
      step_time_s: 1.0
    figure8:
      centre_m: [0.0, 0.0, 2.0]
      amplitude_m: [2.0, 1.0]
      period_s: 12.0
    waypoints:
      points_m:
      - [0.0, 0.0, 2.0]
      - [2.0, 0.0, 2.0]
      - [2.0, 2.0, 3.0]
      - [0.0, 2.0, 2.0]
      - [0.0, 0.0, 2.0]
      segment_time_s: 4.0
  initial:
    pos_m: [0.5, 0.5, 0.5]
    vel_m_s: [0.0, 0.0, 0.0]
    euler_rad: [0.0, 0.0, 0.0]
    euler_rate_rad_s: [0.0, 0.0, 0.0]
  duration_s: 20.0
  metrics_start_s: 2.0
  disturbance:
    scale: 1.0
    sinusoid:
      pos_amp_m_s2: [0.1, 0.1, 0.1]
      pos_freq_rad_s: 1.0
      att_amp_rad_s2: [0.1, 0.1, 0.1]
      att_freq_rad_s: 0.5
    wind_m_s2: [0.0, 0.0, 0.0]
    gusts: null
sim: {plant_rate_hz: 1000.0, link_delay_s: 0.0, telemetry_delay_s: 0.0}
sitl:
  bind_host: 127.0.0.1
  remote_host: 127.0.0.1
  offboard_local_port: 14580
  offboard_remote_port: 14540
  gcs_local_port: 18570
  gcs_remote_port: 14550
  sysid: 1
  compid: 1
  initial_heading_ned_deg: 0.0
  arming_refused_after_boot_s: 4.0
  offboard_loss_action: rtl
  offboard_loss_delay_s: 0.03
  mode_after_boot: hold
  status_every_s: 10.0
  px4: {COM_OF_LOSS_T: 1.0, COM_OBL_RC_ACT: 0, COM_DISARM_LAND: 2.0, COM_DISARM_PRFLT: 10.0,
    MPC_THR_HOVER: 0.5, MPC_Z_V_AUTO_DN: 1.5, MPC_Z_V_AUTO_UP: 3.0, MPC_TKO_SPEED: 1.5,
    MPC_LAND_SPEED: 0.7, MPC_LAND_ALT1: 10.0, MPC_LAND_ALT2: 5.0, MPC_XY_CRUISE: 5.0,
    MIS_TAKEOFF_ALT: 2.5, RTL_RETURN_ALT: 60.0, RTL_CONE_ANG: 45.0, LNDMC_TRIG_TIME: 1.0}
  home: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
  noise:
    enabled: false
    seed: 0
    pos_std_m: [0.02, 0.02, 0.03]
    vel_std_m_s: [0.03, 0.03, 0.04]
    att_std_rad: 0.003
    rate_std_rad_s: 0.01
    acc_std_m_s2: 0.05
    delay_s: 0.0
safety: {max_altitude_m: 30.0, geofence_radius_m: 20.0, breach_action: land, signal_action: land}
daemon:
  connect: udpin:127.0.0.1:14540
  source_system: 1
  source_component: 191
  target_system: 0
  heartbeat_timeout_s: 15.0
  link_lost_s: 3.0
  reconnect_timeout_s: 0.0
  telemetry_timeout_s: 10.0
  telemetry_ready_samples: 10
  attitude_rate_hz: 50.0
  attitude_max_age_s: 0.1
  dt_min_s: 0.002
  dt_max_s: 0.05
  stop_streams: [30, 33, 105, 331, 74, 83, 85, 141, 111, 1, 2, 4, 147, 242]
  prime_vehicle_s: 1.0
  command_timeout_s: 0.5
  command_retries: 3
  command_backoff: 1.5
  mode_ack_window_s: 0.3
  confirm_timeout_s: 3.0
  offboard_attempts: 3
  offboard_retry_s: 1.0
  arm: true
  arm_timeout_s: 30.0
  arm_retry_s: 1.0
  operator_arm_timeout_s: 300.0
  takeoff_vehicle_s: 5.0
  ground_height_m: 0.15
  track_vehicle_s: 20.0
  metrics_start_s: 2.0
  descend_height_m: 1.0
  descend_speed_m_s: 3.0
  land_timeout_s: 120.0
  yaw_rate_feedforward: false
  stream_while_landing: true
montecarlo:
  mass_scale: [1.0, 1.3]
  inertia_scale: [1.0, 1.3]
  drag_scale: [1.0, 1.0]
  disturbance_scale: [1.0, 5.0]
  gust_std_m_s2: [0.0, 0.0]
  gust_tau_s: 0.5
  initial_pos_offset_m: 0.0
  initial_euler_offset_rad: 0.0
  link_delay_s: [0.0, 0.02]
  success_pos_rms_m: 0.02
  n: 64
  seed: 0
