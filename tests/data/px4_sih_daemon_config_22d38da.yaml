# The daemon's sections (vehicle, position_controller, safety, daemon) of the config the
# genuine PX4 SIH flights flew: ../shared/data/px4-sih/daemon_helix_default/config.yaml
# (configs/px4-sih.yaml of 22d38da, dumped by offboard run; the three daemon_* folders differ
# only by their --set / --trajectory arguments, tests/data/px4_sih_daemon_flights.json "sets").
# The same values, for tests/sitl/test_px4_closed_loop_prediction.py: the daemon of that day,
# every feature added since switched off by the keys' absence.
vehicle:
  mass_kg: 1.0
  inertia_kg_m2: [0.025, 0.025, 0.03]
  rotor_inertia_kg_m2: 2.8385e-05
  arm_length_m: 0.2
  drag_lin_n_s_m: [1.0, 1.0, 1.0]
  drag_ang_n_s_rad: [0.025, 0.025, 0.025]
  thrust_coeff: 1.0
  torque_coeff: 0.02
  gravity_m_s2: 9.81
  rotor_thrust_max_n: 5.0
  rotor_thrust_min_n: 0.0
  thrust_model: {kind: rotor_max, hover_thrust_norm: 0.49}
position_controller:
  alpha: [2.5, 2.5, 2.5]
  beta: [0.75, 0.75, 0.75]
  c1: [5.0, 5.0, 5.0]
  c2: [0.5, 0.5, 0.5]
  switching: sat
  eps: 0.05
  e_min: 0.001
  literal_signs: false
  rate_hz: 100.0
  rbf:
    nodes: 5
    width: 0.5
    centre_range: [-2.0, 2.0]
    input: errors
    input_scale: [0.25, 1.0]
    gamma: 50.0
    leakage: 0.0
    e_modification: 0.0
    weight_bound: 3.0
    freeze_when_saturated: true
  tilt_max_rad: 0.5
  thrust_min_n: 0.5
  thrust_max_n: 12.0
  thrust_xy_margin_n: 3.0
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
  delay_compensation: true
  timesync_rate_hz: 5.0
  delay_max_s: 0.2
