"""ROS 2 node ``scripted_commander``: open-loop PWM excitation (no feedback), one Command(k) per Measurement(k).

The PWM is a pure function of t_k (:class:`heli_controller.core.excitation.HoverMultisine`); the node only answers
each measurement with the command for the same step, which is what keeps the lockstep plant going.
"""

from __future__ import annotations

from typing import Any

from heli_common import topics
from heli_common.model_params import NOMINAL_PARAMS, nominal_from_parameters
from heli_common.paramspec import min_publisher_specs
from heli_common.realtime import gc_safe_point
from heli_common.ros import (
    STEP_DATA_QOS,
    FinishableNode,
    ReadinessGate,
    RecordMessage,
    declare_parameters,
    exit_process,
    measurement_from_msg,
    node_faults,
    run_node,
)
from heli_common.signals import Command
from heli_controller.scripted import COMMANDER_PARAMS, SOURCE, make_profile, scripted_command


class ScriptedCommander(FinishableNode):
    def __init__(self, **node_kwargs: object) -> None:
        super().__init__("scripted_commander", **node_kwargs)
        self.p = declare_parameters(self, COMMANDER_PARAMS + NOMINAL_PARAMS + min_publisher_specs(("measurement",)))
        self.faults = node_faults(self)  # test-only, from the environment (heli_common.faults)
        self.profile = make_profile(self.p)
        self.params = nominal_from_parameters(self.p).params  # the hover PWM's model
        from heli_msgs.msg import Command as CommandMsg
        from heli_msgs.msg import Measurement as MeasurementMsg

        self.pub_command = self.create_publisher(CommandMsg, topics.COMMAND, STEP_DATA_QOS)
        self._out = RecordMessage(Command, CommandMsg, source=SOURCE)
        self.sub_measurement = self.create_subscription(
            MeasurementMsg, topics.MEASUREMENT, self._on_measurement, STEP_DATA_QOS
        )
        sources = {}  # an external plant: wait to have matched its /heli/measurement publisher
        if self.p["min_publishers.measurement"] > 0:
            sources["measurement (external plant)"] = (self.sub_measurement, self.p["min_publishers.measurement"])
        self.gate = ReadinessGate(self, {"command": (self.pub_command, self.p["min_subscribers.command"])}, sources)

    def _on_measurement(self, msg: Any) -> None:
        m = measurement_from_msg(msg, self.p["ts_s"])
        if 0 <= self.faults.stop_at_step <= m.step:
            if m.step == self.faults.stop_at_step:
                self.get_logger().warning(f"fault injection: no longer answering from step {m.step}")
            return
        cmd = scripted_command(self.profile, self.params, m.step, m.t_s)
        out = self._out.fill(cmd)
        if m.step == self.faults.nan_at_step:
            out.u_theta_pwm = float("nan")
            self.get_logger().warning(f"fault injection: NaN command at step {m.step}")
        self.pub_command.publish(out)
        gc_safe_point(self.get_name())  # the command is out: idle until the next measurement


NODE_CLASS = ScriptedCommander  # what the composed layout instantiates (heli_bringup.composed)


def main(argv: list[str] | None = None) -> int:
    return run_node(ScriptedCommander, argv)


if __name__ == "__main__":
    exit_process(main())
