# plant-sitl with realistic telemetry: configs/sitl.yaml plus seeded sensor noise and a
# reporting delay of a GPS/EKF-like size (what a real PX4 reports), for judging a controller on
# telemetry like a real PX4's.
# plant-sitl: the paper's vehicle (Table 1) as a PX4 look-alike. Thrust model stated: hover at
# 0.5 normalised thrust, thrust-to-weight 2 (4 x 3.6297 N = 2 m g), as MPC_THR_HOVER assumes.
# Complete config (the daemon's sections are flight.yaml's), so `offboard demo` can fly the
# same file; the SITL itself reads plant, attitude_controller, scenario.disturbance, sim, sitl.
vehicle: &airframe
  mass_kg: 0.74
  inertia_kg_m2: [4.0e-3, 4.0e-3, 8.4e-3]
  rotor_inertia_kg_m2: 2.8385e-5
  arm_length_m: 0.2
  drag_lin_n_s_m: [5.567e-4, 5.567e-4, 5.567e-4]
  drag_ang_n_s_rad: [5.567e-4, 5.567e-4, 5.567e-4]
  thrust_coeff: 1.0
  torque_coeff: 1.0
  gravity_m_s2: 9.81
  # departure: real rotors have a thrust limit. Thrust-to-weight 2 (4 x 3.6297 N = 2 m g),
  # so that hover is 0.5 normalised thrust, as PX4's MPC_THR_HOVER default assumes.
  rotor_thrust_max_n: 3.6297
  rotor_thrust_min_n: 0.0
  thrust_model: {kind: hover, hover_thrust_norm: 0.5}

plant:
  <<: *airframe
  mass_scale: 1.0
  inertia_scale: 1.0
  drag_scale: 1.0

position_controller:
  # departure: 100 Hz, the LOCAL_POSITION_NED rate a companion computer gets from PX4,
  # instead of 1 kHz; the attitude loop below runs 5x faster (ERRATA: the cascade needs it).
  rate_hz: 100
  # departure: a gentler position surface. With beta = 0.5 the surface is infinitely steep
  # at e = 0, and at 100 Hz against a real attitude loop the cascade limit-cycles (ERRATA);
  # beta = 0.75 keeps the terminal (finite-time) shape with a finite small-signal stiffness,
  # and c1 = 5 (plus c2/eps = 10 inside the boundary layer) keeps the s-loop about 5x slower
  # than the attitude loop.
  alpha: 2.5
  beta: 0.75
  c1: 5.0
  c2: 0.5
  # departure: a boundary layer instead of sign(): sign() at 100 Hz makes the attitude
  # reference chatter; sat(s/eps) is sign() for |s| > eps and linear inside.
  switching: sat
  eps: 0.05
  e_min: 1.0e-3
  rbf:
    nodes: 5
    width: 0.5
    centre_range: [-2.0, 2.0]
    # departure: the network sees the tracking errors [e, e_dot], normalised by 5 cm and
    # 0.25 m/s, instead of the raw 15-dimensional state (ERRATA: as printed every Gaussian
    # is zero). Its centre node is then active near the sliding manifold only, where it
    # learns what the model lacks (mass error, disturbance, reference acceleration); large
    # transients fall outside it and do not wind it up.
    input: errors
    input_scale: [0.25, 1.0]
    gamma: 50.0           # effective integral gain gamma |phi|^2 ~ c_eff^2 / 4
    leakage: 0.0
    # departure: projection bound on the weights (the output stays below ~3 m/s^2), and no
    # adaptation while the thrust or tilt limit is active (conditional-integration anti-windup)
    weight_bound: 3.0
    freeze_when_saturated: true
  # departure: a tilt limit (PX4's MPC_TILTMAX_AIR plays this role)
  tilt_max_rad: 0.5
  # departure: thrust limits that leave the rotors torque headroom (12 N of the 14.5 N the
  # rotors can give), keeping 3 N for horizontal control when the vertical saturates (PX4's
  # MPC_THR_XY_MARG does the same)
  thrust_min_n: 0.5
  thrust_max_n: 12.0
  thrust_xy_margin_n: 3.0

attitude_controller:
  # departure: 500 Hz and gains several times faster than the position loop (ERRATA: with
  # the position gains the attitude settles into a limit cycle of a few tenths of a radian)
  rate_hz: 500
  alpha: 12.0
  beta: 0.5
  c1: 40.0
  c2: 2.0
  switching: sat
  eps: 0.1
  e_min: 1.0e-3
  command_filter_rad_s: 200.0
  # departure: torque limits (the arm and the motors bound them; leave thrust headroom)
  torque_max_nm: [0.3, 0.3, 0.2]
  rbf:
    nodes: 7
    width: 0.5
    centre_range: [-3.0, 3.0]
    # departure: as in the position loop, the network sees the errors [e, e_dot],
    # normalised by 0.05 rad and 0.5 rad/s
    input: errors
    input_scale: [0.05, 0.5]
    gamma: 100.0
    leakage: 0.0
    weight_bound: 5.0
    freeze_when_saturated: true

scenario:
  trajectory:
    name: paper
    yaw_rad: 0.0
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

sim:
  plant_rate_hz: 1000
  link_delay_s: 0.0
  telemetry_delay_s: 0.0

sitl:
  bind_host: 127.0.0.1
  remote_host: 127.0.0.1
  offboard_local_port: 14580     # PX4 SITL instance 0: onboard/API link 14580 -> 14540
  offboard_remote_port: 14540
  gcs_local_port: 18570          # GCS link 18570 -> 14550
  gcs_remote_port: 14550
  sysid: 1
  compid: 1
  initial_heading_ned_deg: 0.0   # boots nose north, like PX4's SIH
  arming_refused_after_boot_s: 4.0
  offboard_loss_action: rtl      # PX4 main without RC
  offboard_loss_delay_s: 0.03    # genuine PX4 main: failsafe EVENT stamped COM_OF_LOSS_T + 0.037 s after the last setpoint
  mode_after_boot: hold
  status_every_s: 10.0
  px4:                           # PX4 defaults
    COM_OF_LOSS_T: 1.0
    COM_OBL_RC_ACT: 0
    COM_DISARM_LAND: 2.0
    COM_DISARM_PRFLT: 10.0
    MPC_THR_HOVER: 0.5
    MPC_Z_V_AUTO_DN: 1.5
    MPC_Z_V_AUTO_UP: 3.0
    MPC_TKO_SPEED: 1.5
    MPC_LAND_SPEED: 0.7
    MPC_LAND_ALT1: 10.0
    MPC_LAND_ALT2: 5.0
    MPC_XY_CRUISE: 5.0
    MIS_TAKEOFF_ALT: 2.5
    RTL_RETURN_ALT: 60.0
    RTL_CONE_ANG: 45.0
    LNDMC_TRIG_TIME: 1.0
  home: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
  noise:
    enabled: true
    seed: 1
    pos_std_m: [0.02, 0.02, 0.03]      # EKF2 local position with GPS: centimetres
    vel_std_m_s: [0.03, 0.03, 0.04]
    att_std_rad: 0.003                 # about 0.2 deg
    rate_std_rad_s: 0.01               # gyro noise after PX4's filters
    acc_std_m_s2: 0.05
    delay_s: 0.02                      # estimator + link latency
