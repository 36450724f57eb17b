"""Nodes validate their parameters at start-up: an out-of-range or inconsistent value fails with exit code 2
and a message naming the parameter (before any topic is created); every setting is a declared ROS parameter.
Each case runs through the node's ``main`` in this process; one process per node shows the same from outside
(the plant's exit code, the estimator's and controller's parameter services)."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from typing import Any

import pytest

from heli_common.domains import DomainLease

pytestmark = pytest.mark.graph
START_TIMEOUT_S = 60  # a node process starting on a loaded machine (imports, DDS): the bound of every wait for it
CALL_ATTEMPTS = 5


BAD_PARAMETERS = [
    ("heli_plant.plant_node", ["-p", "ts_s:=5.0"], "parameter 'ts_s'"),
    ("heli_plant.plant_node", ["-p", "disturbance_case:=0"], "parameter 'disturbance_case'"),
    ("heli_plant.plant_node", ["-p", "mode:=fast"], "parameter 'mode' = 'fast' is not one of"),
    ("heli_plant.plant_node", ["-p", "ts_s:=0.0105"], "whole multiple"),
    ("heli_plant.plant_node", ["-p", "u_theta_min_pwm:=50.0", "-p", "u_theta_max_pwm:=10.0"], "u_theta_min_pwm"),
    (
        "heli_estimator.estimator_node",
        ["-p", "estimator:=particle_filter"],
        "parameter 'estimator' = 'particle_filter'",
    ),
    (
        "heli_estimator.estimator_node",
        ["-p", "estimator:=cnn", "-p", "options.backend:=onnx"],
        "parameter 'options.backend' = 'onnx' is not one of",
    ),
    ("heli_controller.controller_node", ["-p", "scheme:=mpc"], "parameter 'scheme' = 'mpc' is not one of"),
    (
        "heli_controller.controller_node",
        ["-p", "scheme:=pid", "-p", "omega_theta_rad_s:=-1.0"],
        "omega_theta_rad_s",
    ),
    ("heli_controller.controller_node", ["-p", "theta_gains.k3:=-1.0"], "theta_gains"),
    # the models (heli_common.model_params): impossible values and a singular nominal K(0)
    ("heli_plant.plant_node", ["-p", "j_eq_p_kgm2:=0.0"], "j_eq_p_kgm2"),
    ("heli_plant.plant_node", ["-p", "nominal.m_h_kg:=-1.0"], "nominal.m_h_kg"),
    (
        "heli_controller.controller_node",
        ["-p", "nominal.k_yy:=0.0", "-p", "nominal.k_py:=0.0"],
        "'nominal.k_yy' = 0.0: det K(0)",
    ),
    ("heli_estimator.estimator_node", ["-p", "nominal.l_cm_m:=0.0"], "nominal.l_cm_m"),
    (
        "heli_controller.scripted_commander",
        ["-p", "nominal.u_psi_min_pwm:=50.0", "-p", "nominal.u_psi_max_pwm:=10.0"],
        "'nominal.u_psi_min_pwm' (50.0) must be below 'nominal.u_psi_max_pwm'",
    ),
]


def _assert_names_it(stderr: str, needle: str) -> None:
    assert needle in stderr, stderr
    if "out of range" in stderr:  # rclpy's own range check names the limits too
        assert "Min:" in stderr and "Max:" in stderr


@pytest.fixture
def private_domain(monkeypatch):
    """A leased ROS_DOMAIN_ID for DDS participants made in this process (rclpy.init reads the environment)."""
    lease = DomainLease()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(lease.domain_id))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    yield lease.domain_id
    lease.release()


@pytest.mark.parametrize("module, args, needle", BAD_PARAMETERS)
@pytest.mark.timeout(START_TIMEOUT_S)  # a value that passed validation would start the node and wait
def test_bad_parameter_fails_start_up_naming_it(module, args, needle, private_domain, capsys):
    """Every case through the node's own ``main`` (heli_common.ros.run_node: init, declare and validate,
    exit code) in this process: the validation a node process runs, without a process start each."""
    code = importlib.import_module(module).main([module, "--ros-args", *args])
    err = capsys.readouterr().err
    assert code == 2, err
    _assert_names_it(err, needle)


def test_a_node_process_with_a_bad_parameter_exits_with_code_2():
    """The same as a process (``python -m``: the exit code reaches the shell), for the plant; the estimator and
    controller processes are started by test_every_setting_is_a_real_ros_parameter."""
    module, args, needle = BAD_PARAMETERS[0]
    proc = subprocess.run(
        [sys.executable, "-m", module, "--ros-args", *args], capture_output=True, text=True, timeout=START_TIMEOUT_S
    )
    assert proc.returncode == 2, proc.stderr
    _assert_names_it(proc.stderr, needle)


def _get_parameters(
    domain_id: int, node_name: str, names: list[str], served: Any = None, timeout_s: float = START_TIMEOUT_S
) -> dict[str, object]:
    """What `ros2 param get` asks a node: the rcl_interfaces GetParameters / ListParameters services, from a
    probe node of our own in ``domain_id``. ``served``: a node class to build in the probe's context first
    (its ``--ros-args`` in the context's arguments), spun by the same executor; else the node is another
    process."""
    import rclpy
    from rcl_interfaces.srv import GetParameters, ListParameters
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import parameter_value_to_python

    args, node_class = served if served is not None else ([], None)
    context = rclpy.Context()
    rclpy.init(args=args, context=context, domain_id=domain_id)
    nodes = []
    try:
        executor = SingleThreadedExecutor(context=context)
        if node_class is not None:
            nodes.append(node_class(context=context))
        node = rclpy.create_node("param_probe", context=context)
        nodes.append(node)
        for n in nodes:
            executor.add_node(n)
        out: dict[str, object] = {}
        lister = node.create_client(ListParameters, f"/{node_name}/list_parameters")
        getter = node.create_client(GetParameters, f"/{node_name}/get_parameters")
        assert lister.wait_for_service(timeout_sec=timeout_s) and getter.wait_for_service(timeout_sec=timeout_s)

        # A service response can be lost while the client's response reader is still being discovered:
        # call again (bounded).
        def call(client: Any, request: Any) -> Any:
            for _ in range(CALL_ATTEMPTS):
                future = client.call_async(request)
                executor.spin_until_future_complete(future, timeout_sec=timeout_s / CALL_ATTEMPTS)
                if future.done() and future.result() is not None:
                    return future.result()
            raise AssertionError(f"no answer from {client.srv_name} after {CALL_ATTEMPTS} calls")

        out["__names__"] = list(call(lister, ListParameters.Request()).result.names)
        got = call(getter, GetParameters.Request(names=names))
        out.update({n: parameter_value_to_python(v) for n, v in zip(names, got.values, strict=True)})
        return out
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=context)


def _assert_parameters(got: dict[str, object], expected: dict[str, object]) -> None:
    for name, value in expected.items():
        assert got[name] == value, (name, got[name])
    assert not any(n.endswith("_yaml") for n in got["__names__"]), got["__names__"]


CONTROLLER_GPI = (
    ["-p", "theta_gains.k3:=11.5", "-p", "reference.theta.t_start_s:=40.0"],
    {
        "scheme": "feedforward_estimates",
        "theta_gains.k3": 11.5,
        "reference.theta.t_start_s": 40.0,
        "pwm_limits.u_psi_max_pwm": 100.0,
        "anti_windup": True,
    },
)
CONTROLLER_PID = (
    ["-p", "scheme:=pid", "-p", "omega_theta_rad_s:=3.5", "-p", "reference.kind:=steps"],
    {
        "scheme": "pid",
        "omega_theta_rad_s": 3.5,
        "anti_windup": True,
        "reference.kind": "steps",
        "reference.steps.t_s": [0.0],
    },
)
ESTIMATOR_RECONSTRUCTOR = (
    ["-p", "estimator:=reconstructor", "-p", "options.theta_dot0_rad_s:=0.25", "-p", "nominal.k_pp:=0.75"],
    {
        "estimator": "reconstructor",
        "options.theta_dot0_rad_s": 0.25,
        "options.psi_dot0_rad_s": 0.0,
        "nominal.k_pp": 0.75,
        "nominal.b_theta_nms_rad": 0.8,
    },
)
# `ros2 param get /controller nominal.k_pp`: the nominal model, one parameter per field
CONTROLLER_LQR_NOMINAL = (
    ["-p", "scheme:=lqr", "-p", "nominal.k_pp:=0.75", "-p", "nominal.j_eq_p_kgm2:=0.1"],
    {"scheme": "lqr", "nominal.k_pp": 0.75, "nominal.j_eq_p_kgm2": 0.1, "nominal.tau_theta_s": 0.0},
)
# the plant's true model under its own names, and the nominal its measurement uses
PLANT_MODEL = (
    ["-p", "k_pp:=0.7", "-p", "m_h_kg:=1.1", "-p", "nominal.k_pp:=0.75"],
    {"k_pp": 0.7, "m_h_kg": 1.1, "j_eq_y_kgm2": 0.0947, "nominal.k_pp": 0.75, "actuators.tau_psi_s": 0.0},
)


@pytest.mark.parametrize(
    "module, node_name, args, expected",
    [
        ("heli_controller.controller_node", "controller", *CONTROLLER_GPI),
        ("heli_estimator.estimator_node", "estimator", *ESTIMATOR_RECONSTRUCTOR),
    ],
)
def test_every_setting_is_a_real_ros_parameter(module, node_name, args, expected):
    """`ros2 param get /controller scheme` and friends: each setting is a declared parameter of the node
    process (one process per node)."""
    lease = DomainLease()
    env = dict(os.environ, ROS_DOMAIN_ID=str(lease.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.Popen(
        [sys.executable, "-m", module, "--ros-args", *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        _assert_parameters(_get_parameters(lease.domain_id, node_name, list(expected)), expected)
    finally:
        proc.send_signal(2)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        lease.release()


def _served_controller() -> Any:
    from heli_controller.controller_node import ControllerNode

    return ControllerNode


def _served_plant() -> Any:
    from heli_plant.plant_node import PlantNode

    return PlantNode


@pytest.mark.parametrize(
    "node_name, node_class, case",
    [
        ("controller", _served_controller, CONTROLLER_PID),
        ("controller", _served_controller, CONTROLLER_LQR_NOMINAL),
        ("plant", _served_plant, PLANT_MODEL),
    ],
    ids=["pid", "lqr_nominal", "plant_model"],
)
def test_every_setting_of_another_node_is_a_real_ros_parameter(node_name, node_class, case, private_domain):
    """The controller with the PID scheme and a step reference, the LQR with a nominal model, the plant with
    its own model: each built in this process (the same node class and ``--ros-args``), asked through the
    same services."""
    args, expected = case
    served = (["--ros-args", *args], node_class())
    _assert_parameters(_get_parameters(private_domain, node_name, list(expected), served), expected)
