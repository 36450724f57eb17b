# What a real 2-DOF helicopter rig can measure at sample k (t_k = k * Ts, simulated time).
# Published by the plant once per control step. Never carries the disturbance phi or the true torques.
std_msgs/Header header        # stamp: simulated time t_k; frame_id unused
uint64 step                   # sample index k
float64 theta_rad             # pitch angle [rad]
float64 psi_rad               # yaw angle [rad]
float64 u_theta_pwm           # main-rotor PWM actually applied over [t_{k-1}, t_k) after saturation [%PWM]
float64 u_psi_pwm             # tail-rotor PWM actually applied over [t_{k-1}, t_k) after saturation [%PWM]
float64 tau_theta_nominal_nm  # nominal pitch torque K(phi=0)*U, row theta [N*m]
float64 tau_psi_nominal_nm    # nominal yaw torque K(phi=0)*U, row psi [N*m]
