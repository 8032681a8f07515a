# The same daemon against a genuine PX4 SITL with its built-in SIH quadrotor (airframe 10040
# sihsim_quadx, PX4 main): `make px4_sitl sihsim_quadx`, then
#     offboard run --config configs/px4-sih.yaml --connect udpin:127.0.0.1:14540
# Only the vehicle facts differ from flight.yaml; they are PX4's SIH defaults
# (../shared/px4/INTERFACE.md section 12): SIH_MASS 1.0 kg, SIH_IXX/IYY 0.025, SIH_IZZ 0.030
# kg m^2, SIH_T_MAX 5.0 N per rotor, SIH_Q_MAX 0.1 N m per rotor, SIH_L_ROLL 0.2 m, SIH_KDV
# 1.0 N/(m/s), SIH_KDW 0.025. Hover in attitude offboard: 1 kg x g / (4 x 5 N) = 0.49, what
# PX4's hover-thrust estimator reads there (0.491-0.494), hence the rotor_max thrust model.
# (plant, attitude_controller, sim, sitl: only bundled-SITL sections; a real PX4 ignores them.)
vehicle: &airframe
  mass_kg: 1.0
  inertia_kg_m2: [0.025, 0.025, 0.030]
  rotor_inertia_kg_m2: 2.8385e-5
  arm_length_m: 0.2
  drag_lin_n_s_m: [1.0, 1.0, 1.0]           # SIH_KDV (linear)
  drag_ang_n_s_rad: [0.025, 0.025, 0.025]   # SIH_KDW
  thrust_coeff: 1.0
  torque_coeff: 0.02                        # SIH_Q_MAX / SIH_T_MAX
  gravity_m_s2: 9.81
  rotor_thrust_max_n: 5.0                   # SIH_T_MAX
  rotor_thrust_min_n: 0.0
  thrust_model: {kind: rotor_max, hover_thrust_norm: 0.49}

plant:
  <<: *airframe
  rotor_inertia_kg_m2: 0.0                  # SIH has no rotor gyroscopic term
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
  # and c1 (plus c2/eps = 10 inside the boundary layer) keeps the s-loop slower than the
  # attitude loop.
  # issue 14: PX4's inner loop follows an attitude target about 0.2 s late (docs/
  # px4-sih-model.md). Horizontally the surface is gentler (figures: the daemon in process
  # on the SITL's PX4 inner loop, helix): with c1 5 / alpha 2.5 the attitude target moves
  # faster than PX4 follows (80 / 63 % of the east / north error's power above 0.5 Hz,
  # attitude-target RMS 0.074 / 0.057 rad); c1 2 / alpha 1.2 lets the SITL's sensor noise
  # excite the loop (12-31 % above 0.5 Hz of the true error, seeds 1-3); 2.5 / 1.0: 0 %, and
  # 6-14 % with the noise. With the drift filter's b in the loop (daemon.estimator_model) 0.7:
  # alpha 1.0 lets the attitude target reach 0.065 rad (helix seed 2), 0.85 0.063. Vertically
  # (thrust only, no attitude lag) it stays stiff, which holds a 0.8 x or 1.25 x mass to 1-2 cm
  # (2 / 1.2 there: 0.52 / 0.97 m).
  # 2026-12-25: alpha 0.65, c1 2.33, beta 0.9, eps 0.076 and gamma 24 below, with the daemon's
  # observer at 4.65 rad/s and its filter retuned, searched on noise seeds 1-12 against their
  # mean, worst attitude target and twice the drag (docs/px4-sih-model.md, "A retune over
  # twelve seeds"): seeds 13-24, not searched on, 0.036-0.052 m (mean 0.045) against 0.038-0.055
  # m (mean 0.049) with the earlier 0.7 / 2.5 / 0.75 / 0.05 / 20 and 3 rad/s, attitude target
  # <= 0.045 rad against 0.050. Then, on the reproducible lockstep demo (same day), a second
  # search over MAVLink (`offboard demo`, seeds 1-24): beta 0.915, c1 2.84, eps 0.073, gamma 31,
  # the observer at 5.14 rad/s and the filter below; seeds 1-48 0.034-0.057 m (mean 0.044), 43
  # of 48 within 0.05 m (before 37 of 48, mean 0.047), attitude target <= 0.049 rad
  alpha: [0.65, 0.65, 2.5]
  beta: 0.915
  c1: [2.84, 2.84, 5.0]
  c2: 0.5
  # the reference's model force m a_d + k v_d added to the network's output (the helix's
  # drag alone is 2 m/s^2); the network then learns only what the model lacks (without:
  # 0.0094 m, twice the drag 0.072 m; with: 0.0086 / 0.054 m)
  feedforward: true
  # departure: a boundary layer instead of sign(): sign() at 100 Hz makes the attitude
  # reference chatter; sat(s/eps) is sign() for |s| > eps and linear inside.
  switching: sat
  eps: 0.073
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
    # effective integral gain gamma |phi|^2 ~ c_eff^2 / 4. issue 14: 20 (flight.yaml 50): the
    # network learns EKF2's drift as a disturbance, and fast learning puts it into the attitude
    # target (helix, in process: gamma 100 / 50 / 25 / 12 -> attitude target 0.065 / 0.051 /
    # 0.047 / 0.044 rad, position 0.047 / 0.050 / 0.052 / 0.053 m; twice the drag 0.061 /
    # 0.065 / 0.070 / 0.083 m); 24, then 31, with the 2026-12-25 retunes (above)
    gamma: 31.0
    leakage: 0.0
    # departure: projection bound on the weights (the output stays below ~3 m/s^2), and no
    # adaptation while the thrust or tilt limit is active (conditional-integration anti-windup)
    weight_bound: 3.0
    freeze_when_saturated: true
  # departure: a tilt limit (PX4's MPC_TILTMAX_AIR plays this role)
  tilt_max_rad: 0.5
  # departure: thrust limits that leave the rotors torque headroom (16 N of the 20 N the
  # rotors give; 12 N, the earlier limit, cannot lift a 1.25 x heavier vehicle: 12.3 N, no
  # take-off, and twice the drag gives 0.113 m against 0.054 m),
  # keeping 3 N for horizontal control when the vertical saturates (PX4's MPC_THR_XY_MARG
  # does the same)
  thrust_min_n: 0.5
  thrust_max_n: 16.0
  thrust_xy_margin_n: 3.0

daemon:
  # the predictor (offboard/control/predict.py) looks ahead over the measured loop delay
  # plus PX4's attitude lag (best-fit pure delay 216 ms on the identification steps). Without
  # it: 0.189 m, a 0.61 / 0.56 Hz limit cycle (72 / 68 % of the error's power above 0.5 Hz),
  # attitude-target RMS 0.144 / 0.125 rad; with it 0.0086 m, 0 %, 0.012 / 0.004 rad (before
  # the estimator model). 0.22 s with it (0.2: helix 0.051 / 0.047 / 0.052 m)
  # 0.225, then 0.228, with the 2026-12-25 retunes (position_controller)
  inner_loop_delay_s: 0.228
  # the model's mismatch (mass, drag) estimated by a velocity observer and added to the
  # prediction; without: 0.8 x mass 0.114 m, 1.25 x 0.232 m, twice the drag 0.095 m (the
  # prediction's bias holds the error); with: 0.008 / 0.014 / 0.054 m. 1.5 rad/s: 1 rad/s
  # leaves 0.074 m with twice the drag, 2 rad/s lets more of the sensor noise in
  predictor_bias_rad_s: 1.5
  # no low-pass on the roll and pitch sent (daemon.attitude_filter_hz 0). A 2 Hz one helped
  # before the estimator model (attitude-target RMS 0.029 / 0.010 -> 0.012 / 0.004 rad); with
  # it and the observer below it lags the loop: helix seeds 1-3 0.059 / 0.057 / 0.060 m,
  # attitude target 0.059-0.063 rad (2 Hz); 0.056 / 0.055 / 0.059 m, 0.047-0.049 rad (5 Hz);
  # off 0.056 / 0.054 / 0.058 m, 0.043-0.044 rad (in process, the config before the blend and
  # gamma below; with them, 2 Hz: 0.050 / 0.046 / 0.051 m)
  # issue 14: PX4's EKF2 reports a velocity that disagrees with the derivative of the position it
  # reports (sitl.noise: 1.2 m/s per metre of position drift plus 0.1 m/s of its own); a law
  # that regulates the reported position with the reported velocity holds that offset as a
  # position error (0.28 m, helix seed 1, in process). A position observer
  # (predict.observe_position) fed the reported positions and the commands' model acceleration
  # gives the law and the predictor a velocity consistent with the position (its mismatch
  # state replaces predictor_bias_rad_s's observer). 3 rad/s (in process, with the drift filter
  # below, seeds 1-3, take-off at 10.3 s): 0.046 / 0.043 / 0.048 m, attitude target <= 0.049 rad
  # (out of sample 0.048-0.062 m: docs/px4-sih-model.md); 2 rad/s: 0.048 /
  # 0.047 / 0.053 m, twice the drag 0.104 m (0.071 m at 3). Tried and not kept
  # (docs/px4-sih-model.md): a complementary filter, its acceleration state fed forward, a drag
  # state in it, a faster vertical observer.
  # 4.65, then 5.14, with the 2026-12-25 retunes (position_controller)
  position_observer_rad_s: 5.14
  # issue 14: the observer above takes EKF2's drift for motion and its constant-acceleration
  # state mistakes twice the drag for a constant (0.30 m). A Kalman filter of the estimator
  # (offboard/control/drift_kf.py: position drift d, a velocity reported as v + 1.2 d + its own
  # drift, unmodelled acceleration b as a random walk; the model EKF2 as fitted on a genuine
  # PX4 SIH by scripts/px4_estimator_fit.py, the defaults) tells drift from mismatch by the
  # velocity's drift structure: on the genuine daemon flights its drift estimate correlates
  # 0.85-0.93 with LOCAL_POSITION_NED - GPS (scripts/px4_drift_kf_check.py; 0.1 to -0.6
  # without that structure). Its b is fed to the observer with the commands' acceleration, and
  # the predictor adds half of it horizontally, all of it vertically (predictor_bias_gain: the
  # predictor integrates b over its 0.2 s horizon into the velocity the law acts on, and the
  # filter's b carries the drift's noise; all of it: helix 0.050 / 0.048 / 0.054 m, attitude
  # target 0.050-0.052 rad; half of it vertically too: 1.25 x mass 0.10 m, a constant the
  # predictor must take whole). The filter's own velocity (the reported position's derivative
  # as it estimates it) does not lag the drift as the observer's does, but carries its
  # roughness into the attitude target (alone, position_observer_rad_s 0 and bias_psd 0.03:
  # 0.042 / 0.041 / 0.047 m, 0.066-0.069 rad): velocity_blend takes 55 % of it (0: 0.053 /
  # 0.051 / 0.056 m, 0.034-0.039 rad). accel_psd: the filter's trust in the model (the defaults
  # 0.05: attitude target 0.049-0.052 rad). In process: twice the drag 0.30 -> 0.071 m.
  estimator_model:
    enabled: true
    # the 2026-12-25 retunes (position_controller): accel_psd 0.165, bias_psd 0.59
    # horizontally, predictor gain 0.48, a blend of 0.45
    accel_psd_m2_s3: [0.165, 0.165, 0.5]
    bias_psd_m2_s5: [0.59, 0.59, 0.4]
    predictor_bias_gain: [0.48, 0.48, 1.0]
    velocity_blend: 0.45

attitude_controller:
  # The bundled SITL flies PX4's own inner loop here, as a genuine PX4 SIH does: attitude P on
  # the quaternion error, rate PID, gyro filters, allocation and SIH's 50 ms motors, at SIH's
  # 250 Hz, every gain at the SIH airframe's defaults (px4: below; served and settable as PX4
  # parameters). Its fit to the genuine recording: offboard bench px4-fit (docs/px4-sih-model.md).
  # The sliding-mode gains below are used with law: tsmc only.
  law: px4
  px4:
    MC_ROLL_P: 4.0
    MC_PITCH_P: 4.0
    MC_YAW_P: 2.8
    MC_YAW_WEIGHT: 0.4
    MC_ROLLRATE_P: 0.15
    MC_ROLLRATE_I: 0.2
    MC_ROLLRATE_D: 0.003
    MC_PITCHRATE_P: 0.15
    MC_PITCHRATE_I: 0.2
    MC_PITCHRATE_D: 0.003
    MC_YAWRATE_P: 0.2
    MC_YAWRATE_I: 0.1
    MC_YAWRATE_D: 0.0
    MC_YAW_TQ_CUTOFF: 2.0
    IMU_GYRO_CUTOFF: 40.0
    IMU_DGYRO_CUTOFF: 20.0
    SIH_T_TAU: 0.05
  rate_hz: 250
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
  # What PX4 SIH's estimator (EKF2) reports to an offboard link, against SIH's truth in the
  # genuine identification flight (scripts/px4_estimator_fit.py; docs/px4-sih-model.md,
  # "Telemetry"): LOCAL_POSITION_NED drifts slowly from the truth (std 0.10-0.21 m, 4-6 s),
  # its velocity is wrong with it (0.8-1.3 m/s per metre of drift, correlation 0.77-0.90)
  # plus 0.06-0.13 m/s of its own; what is above 0.5 Hz is millimetres; ATTITUDE is not late
  # (0 +- 2 ms) and its fast noise is 0.002 rad. Streams: PX4's onboard rates and what the
  # daemon requests (LOCAL_POSITION_NED 100 Hz, ATTITUDE_QUATERNION 50 Hz, as recorded).
  # The drift is not a stream-latency artefact (the truth shifted -0.2..+0.2 s: 0.205..0.159 m,
  # no minimum; the attitude in the same truth messages is 0 +- 4 ms off). On the daemon
  # flights, against SIH's GPS (GPS_RAW_INT, its 0.2 m white noise taken off), it is 0.10-0.12 m
  # pooled at 0.8-1.4 m/s: a proxy on 30-40 s, kept at the truth's 0.178 m (docs/px4-sih-model.md).
  # The white noises, the vertical drift's tau and smoothing and the velocity drift's tau fit
  # the errors' spectra (RMS per band, 0.02-10 Hz): every band from 0.1 to 10 Hz within 1.67 x
  # of PX4's (tests/sitl/test_estimator_spectrum.py); the time-domain fit alone had twice PX4's
  # white noise and a vertical drift 1.6-10 x too rough above 0.5 Hz.
  noise:
    enabled: true
    seed: 1
    pos_std_m: [0.0058, 0.0058, 0.0006]
    vel_std_m_s: [0.002, 0.002, 0.002]
    att_std_rad: 0.0023
    rate_std_rad_s: 0.0
    acc_std_m_s2: 0.0
    delay_s: 0.0
    pos_drift_std_m: [0.178, 0.178, 0.099]
    pos_drift_tau_s: [3.85, 3.85, 2.26]
    pos_drift_smooth_s: [1.0, 1.0, 0.86]
    vel_drift_pos_gain_per_s: [1.21, 1.21, 0.82]
    vel_drift_std_m_s: [0.108, 0.108, 0.061]
    vel_drift_tau_s: [2.79, 2.79, 0.94]
    # ATTITUDE's slow bias against the truth was measured too (std 0.020 / 0.020 / 0.073 rad,
    # 4.4 / 12.4 / 4.8 s): off here, as `att_bias_std_rad: [0.02, 0.02, 0.073]`,
    # `att_bias_tau_s: [4.4, 12.4, 4.8]` it moves every prediction further above PX4's
    # (medians +21 to +24 % instead of +14 %; docs/px4-sih-model.md).
    att_bias_std_rad: [0.0, 0.0, 0.0]
