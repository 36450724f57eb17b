#!/usr/bin/env python3
"""A user's own controller node, outside heli-sil's packages: it subscribes to /heli/measurement and publishes
heli_msgs/Command on /heli/command, one command per measurement, with the measurement's step. Here a PD law
per axis in torques with gravity compensation, velocities by a backward difference; replace `control`.

Start a run that waits for it (`controller: {external: true, name: my_pd}` in the scenario), then start this
node in the same ROS_DOMAIN_ID (the bringup prints it, `--domain-id` chooses it):

    heli-sil run examples/external_controller/case2_external.yaml --domain-id 43 &
    ROS_DOMAIN_ID=43 python examples/external_controller/external_controller_node.py

What any node (rclpy, rclcpp, MATLAB/Simulink ROS Toolbox) must do:
docs/controllers.md#a-controller-as-your-own-node.
"""

import math
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from heli_msgs.msg import Command, Measurement

TS_S = 0.01  # sample period of the scenario [s]
MGL = 1.03 * 9.81 * 0.164  # m g L of Table 4 [N·m]: gravity torque m g L cos θ
K_PP, K_PY, K_YP, K_YY = 0.7901, 0.0329, 0.1426, -0.5078  # nominal input matrix K(0) [N·m/%PWM], Table 4
KP_THETA, KD_THETA, KP_PSI, KD_PSI = 10.0, 1.0, 4.0, 1.0  # PD gains [N·m/rad], [N·m·s/rad]
THETA_REF, PSI_REF = -0.7, -0.3  # set points [rad] (Table 3's values before 45 s)
U_LIMIT = 100.0  # PWM saturation [%PWM]
QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE
)  # the graph's per-step QoS


class PdController(Node):
    def __init__(self) -> None:
        super().__init__("my_pd_controller")
        self.last: tuple[int, float, float] | None = None  # (step, θ, ψ) of the previous measurement
        self.pub = self.create_publisher(Command, "/heli/command", QOS)
        self.create_subscription(Measurement, "/heli/measurement", self.on_measurement, QOS)

    def control(self, m: Measurement) -> tuple[float, float, float, float]:
        theta_dot = psi_dot = 0.0
        if self.last is not None and self.last[0] == m.step - 1:
            theta_dot = (m.theta_rad - self.last[1]) / TS_S
            psi_dot = (m.psi_rad - self.last[2]) / TS_S
        self.last = (m.step, m.theta_rad, m.psi_rad)
        tau_theta = MGL * math.cos(THETA_REF) - KP_THETA * (m.theta_rad - THETA_REF) - KD_THETA * theta_dot
        tau_psi = -KP_PSI * (m.psi_rad - PSI_REF) - KD_PSI * psi_dot
        det = K_PP * K_YY - K_PY * K_YP  # U = K(0)⁻¹ τ
        u_theta = (K_YY * tau_theta - K_PY * tau_psi) / det
        u_psi = (K_PP * tau_psi - K_YP * tau_theta) / det
        clip = lambda u: min(max(u, -U_LIMIT), U_LIMIT)  # noqa: E731
        return clip(u_theta), clip(u_psi), u_theta, u_psi

    def on_measurement(self, m: Measurement) -> None:
        u_theta, u_psi, u_theta_unsat, u_psi_unsat = self.control(m)
        self.pub.publish(
            Command(
                header=m.header,  # stamp t_k: the command answers Measurement(k)
                step=m.step,
                u_theta_pwm=u_theta,
                u_psi_pwm=u_psi,
                u_theta_unsat_pwm=u_theta_unsat,
                u_psi_unsat_pwm=u_psi_unsat,
                source="my_pd",
            )
        )


def main() -> int:
    rclpy.init()
    node = PdController()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
