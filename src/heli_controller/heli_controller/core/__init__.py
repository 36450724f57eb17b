"""Controller core (no rclpy): references (Table 3), GPI (26), feedforward (25), the two schemes of
Sections III and V, and the in-process closed loop used as the reference for the ROS graph."""
