"""``layout: composed``: every node of a run — plant, estimators, controller, recorder — as separate rclpy
nodes in ONE process and ONE executor (ROS 2's composition idea applied to rclpy).

The nodes are the same classes the ``separate`` layout starts as processes (each node module's
``NODE_CLASS``), built with the same parameter files (``--params-file`` and ``__node:=`` as node-local
arguments), so topics, QoS, names, parameters, ``~/ready`` and ``~/start`` services and the bag are the
same; messages still go through the rmw, so ``ros2 topic echo`` from another process sees them. The
supervisor starts this one process and reads the outcome from ``--status`` (JSON: exit code, the node that
failed and why), so a fault still names the node.

The process ends when the driver (plant or player) and the recorder have both finished, when any node
fails (exit code and reason of the first node that failed), or on SIGINT/SIGTERM/parent death (the
recorder drains first). Like every node process it exits when the bringup dies.
"""

from __future__ import annotations

import argparse
import importlib
import json
import signal
import sys
from pathlib import Path
from typing import Any

from heli_common.realtime import REALTIME_ARGUMENT, realtime_from_argv
from heli_common.ros import (
    ACK_TIMEOUT_S,
    EXIT_BAD_PARAMETER,
    EXIT_OK,
    EXIT_RUNTIME_FAULT,
    INTERRUPT_ACK_BUDGET_S,
    FinishableNode,
    ParameterValidationError,
    RunFault,
    apply_process_realtime,
    exit_process,
    make_executor,
    wait_for_acks,
    watch_parent,
)

SPIN_SLICE_S = 0.1
RECORDER = "recorder"
COMPOSED = "composed"


def node_cli_args(name: str, params_file: str) -> list[str]:
    return ["--ros-args", "-r", f"__node:={name}", "--params-file", params_file]


def write_status(path: Path | None, code: int, node: str = "", reason: str = "") -> None:
    if path is not None:
        path.write_text(json.dumps({"exit_code": code, "node": node, "reason": reason}), encoding="utf-8")


def read_status(path: Path) -> dict[str, Any]:
    """The composed process's outcome ({} if it died before writing it)."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def main(argv: list[str] | None = None) -> int:
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from rclpy.task import Future

    ap = argparse.ArgumentParser(prog="composed", description=__doc__.split("\n\n")[0])
    ap.add_argument("--spec", type=Path, required=True, help="JSON list of {name, module, params_file}")
    ap.add_argument("--driver", default="plant", help="node whose finish ends the run (with the recorder's)")
    ap.add_argument("--status", type=Path, help="where to write the outcome (JSON)")
    ap.add_argument("--executor", default="events")
    ap.add_argument(
        REALTIME_ARGUMENT.rstrip("="),
        default="",
        help="real-time settings of the process, JSON (heli_common.realtime; applied once every node is built)",
    )
    args = ap.parse_args(argv)
    spec = json.loads(args.spec.read_text(encoding="utf-8"))

    interrupted: list[int] = []
    watch_parent(interrupted)
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    previous = {
        s: signal.signal(s, lambda signum, _frame: interrupted.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)
    }
    nodes: dict[str, FinishableNode] = {}
    drains: dict[str, Any] = {}
    code, failed_node, reason = EXIT_OK, "", ""
    try:
        for entry in spec:
            module = importlib.import_module(entry["module"])
            try:
                nodes[entry["name"]] = module.NODE_CLASS(cli_args=node_cli_args(entry["name"], entry["params_file"]))
            except ParameterValidationError as exc:
                print(f"[ERROR] {entry['name']}: {exc}", file=sys.stderr, flush=True)
                write_status(args.status, EXIT_BAD_PARAMETER, entry["name"], str(exc))
                return EXIT_BAD_PARAMETER
            except RunFault as exc:
                print(f"[ERROR] {entry['name']}: {exc}", file=sys.stderr, flush=True)
                write_status(args.status, exc.exit_code, entry["name"], str(exc))
                return exc.exit_code
            if getattr(module, "DRAIN", None) is not None:
                drains[entry["name"]] = module.DRAIN
        if args.realtime:
            apply_process_realtime(realtime_from_argv([REALTIME_ARGUMENT + args.realtime]), COMPOSED)
        executor = make_executor(args.executor)
        for node in nodes.values():
            executor.add_node(node)
        stop = Future()
        finished: list[FinishableNode] = []

        def on_finish(node: FinishableNode) -> None:
            finished.append(node)
            ended = {n.get_name() for n in finished}
            if node.exit_code != EXIT_OK or (args.driver in ended and (RECORDER not in nodes or RECORDER in ended)):
                if not stop.done():
                    stop.set_result(True)

        for node in nodes.values():
            node.finish_future.add_done_callback(lambda _f, n=node: on_finish(n))
        while rclpy.ok() and not stop.done() and not interrupted:
            executor.spin_until_future_complete(stop, timeout_sec=SPIN_SLICE_S)
        failures = [n for n in finished if n.exit_code != EXIT_OK]
        if failures:
            code, failed_node, reason = (
                failures[0].exit_code or EXIT_RUNTIME_FAULT,
                failures[0].get_name(),
                failures[0].exit_reason,
            )
        stopping = bool(interrupted or failures)
        for name, drain in drains.items():
            if stopping and not nodes[name].finish_future.done():
                drain(executor, nodes[name])
        wait_for_acks(
            [p for n in nodes.values() for p in n.publishers],
            INTERRUPT_ACK_BUDGET_S if stopping else ACK_TIMEOUT_S,
            interrupted,
        )
        if failures:
            print(f"[ERROR] {failed_node}: {reason}", file=sys.stderr, flush=True)
        write_status(args.status, code, failed_node, reason)
    finally:
        for node in nodes.values():
            node.destroy_node()
        rclpy.try_shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return code


if __name__ == "__main__":
    exit_process(main())
