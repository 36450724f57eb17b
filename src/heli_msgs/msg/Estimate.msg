# Friction and velocity estimates for sample k, computed from measurements 0..k only.
# Every estimator publishes this message on the same topic, so the controller cannot tell them apart.
std_msgs/Header header        # stamp: simulated time t_k
uint64 step                   # sample index k
float64 beta_theta_nm         # friction torque estimate beta_theta ~ B_theta * theta_dot [N*m]
float64 beta_psi_nm           # friction torque estimate beta_psi ~ B_psi * psi_dot [N*m]
float64 theta_dot_rad_s       # pitch rate estimate, eq. (7) [rad/s]
float64 psi_dot_rad_s         # yaw rate estimate, eq. (7) [rad/s]
bool warmed_up                # false while the estimator's history is still filling
string estimator              # estimator name (e.g. 'cnn', 'truth', 'reconstructor')
