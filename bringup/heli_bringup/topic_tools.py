"""``heli-sil topic list | echo | hz``: the view of a running graph that ``ros2 topic ...`` gives, for a
pip-only install where ros2cli cannot be installed from the package registries (a stand-in; on a distro
install use the real ``ros2 topic`` — it sees the same graph).

* ``list [-t]``: topic names (and types) seen on the ROS_DOMAIN_ID of this shell;
* ``echo TOPIC [--once | -n N] [--reliable]``: messages as YAML in ros2cli's format (``field: value`` lines,
  nested messages indented by two spaces, ``---`` after each message);
* ``hz TOPIC [-n N] [--window W]``: receive rate in the format of ``ros2 topic hz``.

Subscriptions are best effort by default (like ``ros2 topic echo`` against a reliable publisher it still
receives, and it never applies back-pressure to a lockstep run); ``--reliable`` asks for every sample.
Discovery waits are bounded (``--wait``), spun by the executor, never slept.
"""

from __future__ import annotations

import argparse
import importlib
import math
import statistics
import sys
import time
from collections import deque
from typing import Any

from heli_common.command_line import parse_args, prog

DISCOVERY_WAIT_S = 2.0
SPIN_SLICE_S = 0.05
DEFAULT_HZ_WINDOW = 10_000


def to_yaml(msg: Any, indent: int = 0) -> str:
    """A message as ros2cli prints it (``rosidl_runtime_py.message_to_yaml`` style)."""
    pad = " " * indent
    lines = []
    for name in msg.get_fields_and_field_types():
        value = getattr(msg, name)
        if hasattr(value, "get_fields_and_field_types"):
            lines.append(f"{pad}{name}:")
            lines.append(to_yaml(value, indent + 2).rstrip("\n"))
        elif isinstance(value, (list, tuple)) or (hasattr(value, "tolist") and not isinstance(value, str)):
            items = list(value.tolist() if hasattr(value, "tolist") else value)
            if not items:
                lines.append(f"{pad}{name}: []")
            else:
                lines.append(f"{pad}{name}:")
                lines += [f"{pad}- {_scalar(v)}" for v in items]
        else:
            lines.append(f"{pad}{name}: {_scalar(value)}")
    return "\n".join(lines) + "\n"


def _scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isnan(value):
            return ".nan"
        if math.isinf(value):
            return ".inf" if value > 0 else "-.inf"
        return repr(value)
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    return str(value)


def message_class(type_name: str) -> type:
    """``pkg/msg/Name`` → the generated Python class."""
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


class _Session:
    """An rclpy context with one node, shut down on exit."""

    def __enter__(self) -> Any:
        import rclpy

        rclpy.init(args=[])
        self.node = rclpy.create_node("heli_sil_topic_tool")
        return self

    def __exit__(self, *exc: object) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown()

    def spin_for(self, seconds: float) -> None:
        import rclpy

        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            rclpy.spin_once(self.node, timeout_sec=min(SPIN_SLICE_S, max(0.0, deadline - time.monotonic())))

    def topic_types(self, wait_s: float, want: str | None = None) -> dict[str, str]:
        """Topics seen within ``wait_s`` (returns early once ``want`` is seen)."""
        import rclpy

        deadline = time.monotonic() + wait_s
        found: dict[str, str] = {}
        while True:
            found = {n: t[0] for n, t in self.node.get_topic_names_and_types() if t}
            if (want is not None and want in found) or time.monotonic() >= deadline:
                return found
            rclpy.spin_once(self.node, timeout_sec=SPIN_SLICE_S)

    def subscribe(self, topic: str, type_name: str, callback: Any, reliable: bool) -> None:
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        qos = QoSProfile(
            depth=1000,
            history=HistoryPolicy.KEEP_LAST,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        )
        self.sub = self.node.create_subscription(message_class(type_name), topic, callback, qos)


def cmd_list(args: argparse.Namespace) -> int:
    with _Session() as s:
        topics = s.topic_types(args.wait)
    for name in sorted(topics):
        print(f"{name} [{topics[name]}]" if args.show_types else name)
    return 0


def _resolve(s: _Session, topic: str, wait_s: float) -> str | None:
    type_name = s.topic_types(wait_s, want=topic).get(topic)
    if type_name is None:
        print(f"error: topic {topic} not seen within {wait_s} s (is the run on this ROS_DOMAIN_ID?)", file=sys.stderr)
    return type_name


def cmd_echo(args: argparse.Namespace) -> int:
    limit = 1 if args.once else args.count
    with _Session() as s:
        type_name = _resolve(s, args.topic, args.wait)
        if type_name is None:
            return 1
        seen = [0]

        def on_message(msg: Any) -> None:
            if limit and seen[0] >= limit:
                return
            seen[0] += 1
            sys.stdout.write(to_yaml(msg) + "---\n")
            sys.stdout.flush()

        s.subscribe(args.topic, type_name, on_message, args.reliable)
        return _spin_until(s, lambda: bool(limit) and seen[0] >= limit, args.timeout)


def cmd_hz(args: argparse.Namespace) -> int:
    with _Session() as s:
        type_name = _resolve(s, args.topic, args.wait)
        if type_name is None:
            return 1
        stamps: deque[float] = deque(maxlen=args.window + 1)
        received = [0]
        report_every = max(1, args.report_every)

        def on_message(_msg: Any) -> None:
            stamps.append(time.monotonic())
            received[0] += 1
            if received[0] % report_every == 0 and len(stamps) > 1:
                print_rate(stamps)

        s.subscribe(args.topic, type_name, on_message, args.reliable)
        code = _spin_until(s, lambda: bool(args.count) and received[0] >= args.count, args.timeout)
        if len(stamps) > 1:
            print_rate(stamps)
        return code


def print_rate(stamps: deque[float]) -> None:
    """Print a rate block as ``ros2 topic hz`` does."""
    periods = [b - a for a, b in zip(list(stamps)[:-1], list(stamps)[1:], strict=True)]
    mean = statistics.fmean(periods)
    std = statistics.pstdev(periods) if len(periods) > 1 else 0.0
    print(
        f"average rate: {1.0 / mean if mean > 0 else float('inf'):.3f}\n"
        f"\tmin: {min(periods):.3f}s max: {max(periods):.3f}s std dev: {std:.5f}s window: {len(periods)}",
        flush=True,
    )


def _spin_until(s: _Session, done: Any, timeout_s: float) -> int:
    import rclpy

    """Spin until ``done()``, Ctrl-C or the timeout (exit 1 when the timeout came first)."""
    deadline = time.monotonic() + timeout_s if timeout_s > 0 else math.inf
    try:
        while not done() and time.monotonic() < deadline:
            rclpy.spin_once(s.node, timeout_sec=SPIN_SLICE_S)
    except KeyboardInterrupt:
        return 0
    if done() or math.isinf(deadline):
        return 0
    print(f"timed out after {timeout_s} s", file=sys.stderr)
    return 1


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog=prog("python -m heli_bringup.topic_tools"), description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="verb", required=True)
    p = sub.add_parser("list", help="list topics")
    p.add_argument("-t", "--show-types", action="store_true", help="also print each topic's type")
    p.add_argument("--wait", type=float, default=DISCOVERY_WAIT_S, help="discovery time [s]")
    p.set_defaults(func=cmd_list)
    for verb, func, text in (("echo", cmd_echo, "print messages as YAML"), ("hz", cmd_hz, "print the rate")):
        p = sub.add_parser(verb, help=text)
        p.add_argument("topic")
        p.add_argument("--wait", type=float, default=DISCOVERY_WAIT_S, help="discovery time [s]")
        p.add_argument("--reliable", action="store_true", help="reliable subscription (default: best effort)")
        p.add_argument("--timeout", type=float, default=0.0, help="stop after this wall time, 0 = Ctrl-C [s]")
        p.add_argument("-n", "--count", type=int, default=0, help="stop after N messages (0: never)")
        p.set_defaults(func=func)
        if verb == "echo":
            p.add_argument("--once", action="store_true", help="print one message and exit")
        else:
            p.add_argument("--window", type=int, default=DEFAULT_HZ_WINDOW, help="window of periods [samples]")
            p.add_argument("--report-every", type=int, default=100, help="print every N messages")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = parse_args(parser(), argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
