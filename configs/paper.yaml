# The paper as printed (Table 1, Table 2, Section 3), with the readings of ERRATA.md.
# Plant, attitude loop and position loop at 1 kHz, sign() switching, no actuator limits,
# no tilt limit, no bound on the adaptive weights, the paper's raw 15-dimensional RBF inputs.
vehicle: &table1
  mass_kg: 0.74
  inertia_kg_m2: [4.0e-3, 4.0e-3, 8.4e-3]
  rotor_inertia_kg_m2: 2.8385e-5
  arm_length_m: 0.2
  drag_lin_n_s_m: [5.567e-4, 5.567e-4, 5.567e-4]
  drag_ang_n_s_rad: [5.567e-4, 5.567e-4, 5.567e-4]
  thrust_coeff: 1.0          # k_T
  torque_coeff: 1.0          # k_tau
  gravity_m_s2: 9.81
  rotor_thrust_max_n: null   # the paper has no actuator limits
  rotor_thrust_min_n: null   # nor a lower one: eq. 2 is applied as it stands
  thrust_model: {kind: hover, hover_thrust_norm: 0.5}   # only used on the wire

plant:
  <<: *table1
  mass_scale: 1.0
  inertia_scale: 1.0
  drag_scale: 1.0

position_controller:
  rate_hz: 1000
  alpha: 1.1          # Table 2
  beta: 0.5
  c1: 15.0
  c2: 0.5
  switching: sign
  e_min: 1.0e-3       # ERRATA 3 singularity guard
  rbf:
    nodes: 5
    width: 0.4
    centre_range: [-2.0, 2.0]
    input: full       # z = [eta, eta_dot, eta_d, eta_d_dot, eta_d_ddot], unnormalised
    input_scale: null
    gamma: 1.0        # ERRATA 8: W_dot = +gamma Phi s^T
    leakage: 0.0
    weight_bound: null
  tilt_max_rad: null
  thrust_min_n: 0.0
  thrust_max_n: null

attitude_controller:
  rate_hz: 1000
  alpha: 1.1          # ERRATA 9: Table 2's values for the attitude loop too
  beta: 0.5
  c1: 15.0
  c2: 0.5
  switching: sign
  e_min: 1.0e-3
  command_filter_rad_s: 200.0   # ERRATA 4
  torque_max_nm: null
  rbf:
    nodes: 7
    width: 0.4
    centre_range: [-3.0, 3.0]
    input: full
    input_scale: null
    gamma: 1.0
    leakage: 0.0
    weight_bound: null

scenario:
  trajectory:
    name: paper       # p_d = [0.5 sin(0.5t), 2 cos(0.5t), 2 + t], psi_d = 0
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
      pos_amp_m_s2: [0.1, 0.1, 0.1]   # d_x = d_y = d_z = 0.1 sin(t)
      pos_freq_rad_s: 1.0
      att_amp_rad_s2: [0.1, 0.1, 0.1] # d_phi = d_theta = d_psi = 0.1 sin(0.5 t)
      att_freq_rad_s: 0.5
    wind_m_s2: [0.0, 0.0, 0.0]
    gusts: null

sim:
  plant_rate_hz: 1000
  link_delay_s: 0.0
  telemetry_delay_s: 0.0
