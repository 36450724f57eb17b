"""``heli-sil estop``: the e-stop of a running graph — every plant on the ROS_DOMAIN_ID of this shell (or
``--domain-id``) applies zero PWM from its next period and holds it; the run stops with exit code 6.

    heli-sil estop                          # on $ROS_DOMAIN_ID (the bringup prints it)
    heli-sil estop --domain-id 43 --reason "rotor strike"

It publishes one ``std_msgs/String`` (the reason, and who sent it) on ``/heli/estop``, latched (reliable,
transient local), waits (bounded, ``--wait``) until a reader has matched and acknowledged it, and then for the
plant's answer on ``/heli/safety`` (``heli_msgs/SafetyEvent``: zero PWM from step k), and sends it once more
to a reader that its writer matched only after the last send (the recorder, for the bag). The same topic is what the
live viewer's ``/viewer.estop`` parameter and ``ros2 topic pub --once /heli/estop std_msgs/msg/String`` send
(docs/plant.md#stale-command-and-e-stop).

Exit 0 when a plant confirmed; 1 when no reader of /heli/estop appeared or no plant confirmed within the wait.
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
import time

from heli_common.command_line import parse_args, prog

WAIT_S = 5.0
REPEAT_S = 0.5
SPIN_SLICE_S = 0.05
EXIT_NOT_CONFIRMED = 1


def send_estop(reason: str, wait_s: float = WAIT_S) -> tuple[bool, list[str]]:
    """Publish the e-stop and wait (bounded) for the plants' answers: (a reader acknowledged it, the plants'
    lines). The caller's ROS_DOMAIN_ID is the run's."""
    import rclpy
    from rclpy.duration import Duration
    from std_msgs.msg import String

    from heli_common import topics
    from heli_common.ros import LATCHED_QOS
    from heli_msgs.msg import SafetyEvent

    rclpy.init(args=[])
    node = rclpy.create_node(f"heli_sil_estop_{os.getpid()}")
    answers: list[str] = []
    try:

        def on_safety(msg: SafetyEvent) -> None:
            if msg.kind == "estop":
                answers.append(f"{msg.source}: zero PWM from step {msg.step} ({msg.reason})")

        node.create_subscription(SafetyEvent, topics.SAFETY, on_safety, LATCHED_QOS)
        pub = node.create_publisher(String, topics.ESTOP, LATCHED_QOS)
        deadline = time.monotonic() + wait_s
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=SPIN_SLICE_S)
        if pub.get_subscription_count() == 0:
            return False, []
        # Readers are volatile (an e-stop must match any writer): one that matched after a publish missed it, so
        # the e-stop is sent again every REPEAT_S until a plant answers (a plant acts on the first it gets).
        acked = False
        sent_to = 0  # the readers matched at the last publish: each of them has it (reliable, acknowledged)

        def send() -> None:
            nonlocal acked, sent_to
            sent_to = pub.get_subscription_count()
            pub.publish(String(data=reason))
            acked = pub.wait_for_all_acked(Duration(seconds=max(0.0, deadline - time.monotonic()))) or acked

        while not answers and time.monotonic() < deadline:
            send()
            repeat = min(deadline, time.monotonic() + REPEAT_S)
            while not answers and time.monotonic() < repeat:
                rclpy.spin_once(node, timeout_sec=SPIN_SLICE_S)
        # Answered: a reader this writer matched only after the last publish (discovery is not symmetric: the
        # recorder may know this writer before the writer knows it) has not got it; once more for it, so the
        # bag records the e-stop too. Bounded by REPEAT_S; a plant acts on the first it gets.
        follow_up = min(deadline, time.monotonic() + REPEAT_S)
        while answers and time.monotonic() < follow_up:
            if pub.get_subscription_count() > sent_to:
                send()
            rclpy.spin_once(node, timeout_sec=SPIN_SLICE_S)
        return acked, answers
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=prog("python -m heli_bringup.estop"), description=__doc__.split("\n\n")[0])
    ap.add_argument("--domain-id", type=int, help="the run's ROS_DOMAIN_ID (default: this shell's)")
    ap.add_argument("--reason", default="", help="why (recorded in the bag with the sender)")
    ap.add_argument("--wait", type=float, default=WAIT_S, help="bound on the wait for a reader and the answer [s]")
    args = parse_args(ap, argv)
    if args.domain_id is not None:
        os.environ["ROS_DOMAIN_ID"] = str(args.domain_id)
    domain = os.environ.get("ROS_DOMAIN_ID", "0")
    sender = f"heli-sil estop (pid {os.getpid()} on {socket.gethostname()})"
    acked, answers = send_estop(f"{sender}: {args.reason}" if args.reason else sender, args.wait)
    if not acked and not answers:
        print(
            f"error: no reader of /heli/estop acknowledged the e-stop within {args.wait} s on ROS_DOMAIN_ID={domain} "
            "(is the run's ROS_DOMAIN_ID set?)",
            file=sys.stderr,
        )
        return EXIT_NOT_CONFIRMED
    if not answers:
        print(f"e-stop sent on ROS_DOMAIN_ID={domain}; no plant confirmed on /heli/safety within {args.wait} s")
        return EXIT_NOT_CONFIRMED
    for line in answers:
        print(f"e-stop: {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
