format: heli_sil.model/1
name: rig_a
description: 'An emulated rig for examples/rig_emulator: Table 4 with the differences
  an identified rig shows (inertia +6 %, k_pp -4 %, friction B_theta 1.0 and B_psi
  0.27, 20 ms rotor lag); its input unit is %PWM like the paper''s'
input_unit: '%PWM'
parameters:
  r_p_m: 0.432
  r_y_m: 0.233
  l_cm_m: 0.164
  m_h_kg: 1.03
  j_eq_p_kgm2: 0.09921
  j_eq_y_kgm2: 0.0947
  k_pp: 0.7585
  k_yp: 0.1426
  k_yy: -0.5078
  k_py: 0.0329
  b_theta_nms_rad: 1.0
  b_psi_nms_rad: 0.27
  g_m_s2: 9.81
  tau_theta_s: 0.02
  tau_psi_s: 0.02
  slew_theta_pwm_s: 0.0
  slew_psi_pwm_s: 0.0
  u_theta_min_pwm: -100.0
  u_theta_max_pwm: 100.0
  u_psi_min_pwm: -100.0
  u_psi_max_pwm: 100.0
units:
  r_p_m: m
  r_y_m: m
  l_cm_m: m
  m_h_kg: kg
  j_eq_p_kgm2: kg*m^2
  j_eq_y_kgm2: kg*m^2
  k_pp: N*m/%PWM
  k_yp: N*m/%PWM
  k_yy: N*m/%PWM
  k_py: N*m/%PWM
  b_theta_nms_rad: N*m*s/rad
  b_psi_nms_rad: N*m*s/rad
  g_m_s2: m/s^2
  tau_theta_s: s
  tau_psi_s: s
  slew_theta_pwm_s: '%PWM/s'
  slew_psi_pwm_s: '%PWM/s'
  u_theta_min_pwm: '%PWM'
  u_theta_max_pwm: '%PWM'
  u_psi_min_pwm: '%PWM'
  u_psi_max_pwm: '%PWM'
source:
  tool: hand-written for the example
  basis: Table 4 of the paper
