"""``heli-sil param get | set | describe``: what ``ros2 param ...`` does, for a pip-only install where ros2cli
cannot be installed from the package registries (a stand-in; on a distro install use the real ``ros2 param``
— it calls the same services).

    heli-sil param set /controller theta_gains.k3 10.0      # Set parameter successful
    heli-sil param get /controller theta_gains.k3           # Double value is: 10.0
    heli-sil param describe /controller theta_gains.k3      # type, description, range, read-only

The value of ``set`` is read as YAML, as ros2cli does (``10.0`` a double, ``10`` an integer, ``true`` a bool).
Service waits are bounded (``--wait``). Exit 0 on success, 1 when the node refused (the reason is printed) or
did not answer.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import yaml

SERVICE_WAIT_S = 5.0
EXIT_REFUSED = 1
TYPE_NAMES = {1: "Boolean", 2: "Integer", 3: "Double", 4: "String", 5: "Byte array", 6: "Boolean array"}
TYPE_NAMES |= {7: "Integer array", 8: "Double array", 9: "String array"}


def _call(node: Any, srv_type: Any, service: str, request: Any, wait_s: float) -> Any:
    import rclpy

    client = node.create_client(srv_type, service)
    if not client.wait_for_service(timeout_sec=wait_s):
        raise TimeoutError(f"service {service} not available within {wait_s} s (is the run's ROS_DOMAIN_ID set?)")
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=wait_s)
    if not future.done():
        raise TimeoutError(f"no answer from {service} within {wait_s} s")
    return future.result()


def run(args: argparse.Namespace) -> int:
    import rclpy
    from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
    from rclpy.parameter import Parameter, parameter_value_to_python

    node_name = args.node if args.node.startswith("/") else f"/{args.node}"
    rclpy.init(args=[])
    node = rclpy.create_node("heli_sil_param")
    try:
        if args.action == "set":
            value = yaml.safe_load(args.value)
            request = SetParameters.Request(parameters=[Parameter(args.name, value=value).to_parameter_msg()])
            result = _call(node, SetParameters, f"{node_name}/set_parameters", request, args.wait).results[0]
            if not result.successful:
                print(f"Setting parameter failed: {result.reason}")
                return EXIT_REFUSED
            print("Set parameter successful")
            return 0
        if args.action == "get":
            request = GetParameters.Request(names=[args.name])
            values = _call(node, GetParameters, f"{node_name}/get_parameters", request, args.wait).values
            if not values or values[0].type == 0:
                print("Parameter not set.")
                return EXIT_REFUSED
            print(f"{TYPE_NAMES.get(values[0].type, 'Unknown')} value is: {parameter_value_to_python(values[0])}")
            return 0
        request = DescribeParameters.Request(names=[args.name])
        d = _call(node, DescribeParameters, f"{node_name}/describe_parameters", request, args.wait).descriptors[0]
        print(f"Parameter name: {d.name}\n  Type: {TYPE_NAMES.get(d.type, 'Unknown')}\n  Description: {d.description}")
        print("  Constraints:")
        if d.read_only:
            print("    Read only: true")
        for r in d.floating_point_range:
            print(f"    Min value: {r.from_value}\n    Max value: {r.to_value}")
        for r in d.integer_range:
            print(f"    Min value: {r.from_value}\n    Max value: {r.to_value}")
        if d.additional_constraints:
            print(f"    {d.additional_constraints}")
        return 0
    except TimeoutError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="heli-sil param", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="action", required=True)
    for action in ("get", "set", "describe"):
        p = sub.add_parser(action)
        p.add_argument("node", help="node name, e.g. /controller")
        p.add_argument("name", help="parameter name, e.g. theta_gains.k3")
        if action == "set":
            p.add_argument("value", help="new value, read as YAML (10.0, 10, true, text)")
        p.add_argument("--wait", type=float, default=SERVICE_WAIT_S, help="bound on every service wait [s]")
    return run(ap.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
