# References and tracking errors used by the controller at sample k.
std_msgs/Header header           # stamp: simulated time t_k
uint64 step                      # sample index k
float64 theta_ref_rad            # pitch reference theta* [rad]
float64 theta_ref_dot_rad_s      # d theta*/dt [rad/s]
float64 theta_ref_ddot_rad_s2    # d^2 theta*/dt^2 [rad/s^2]
float64 psi_ref_rad              # yaw reference psi* [rad]
float64 psi_ref_dot_rad_s        # d psi*/dt [rad/s]
float64 psi_ref_ddot_rad_s2      # d^2 psi*/dt^2 [rad/s^2]
float64 e_theta_rad              # e_theta = theta - theta* [rad]
float64 e_psi_rad                # e_psi = psi - psi* [rad]
