# Ground truth of the simulated plant at sample k. For evaluation only: no controller or estimator
# (except the explicitly named 'truth' oracle) may subscribe to it.
std_msgs/Header header        # stamp: simulated time t_k
uint64 step                   # sample index k
float64 theta_rad             # pitch angle [rad]
float64 psi_rad               # yaw angle [rad]
float64 theta_dot_rad_s       # pitch rate [rad/s]
float64 psi_dot_rad_s         # yaw rate [rad/s]
float64 friction_theta_nm     # viscous friction torque B_theta * theta_dot [N*m]
float64 friction_psi_nm       # viscous friction torque B_psi * psi_dot [N*m]
float64 phi_rad               # tail-rotor incidence angle (the disturbance) [rad]
float64 tau_theta_nm          # true applied pitch torque K(phi)*U, row theta [N*m]
float64 tau_psi_nm            # true applied yaw torque K(phi)*U, row psi [N*m]
