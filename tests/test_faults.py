"""Test-only fault injection is not part of any node's public surface: no declared parameter names a fault
(so ``ros2 param list`` shows none); the harness passes faults in ``HELI_SIL_TEST_FAULTS`` instead."""

from __future__ import annotations

import pytest

from heli_common.faults import FAULTS_ENV, InjectedFaults, faults_variable, injected_faults, parse_faults

FAULT_WORDS = ("fault", "fail_at", "stop_at", "kill_at", "nan_at")


def node_parameter_tables():
    from heli_bringup.recorder import RECORDER_PARAMS
    from heli_controller.controller_node import controller_params
    from heli_controller.core.catalogue import BUILTIN_CONTROLLERS
    from heli_controller.scripted import COMMANDER_PARAMS
    from heli_estimator.estimator_node import ESTIMATOR_PARAMS
    from heli_plant.plant_config import PLANT_PARAMS

    return {
        "plant": PLANT_PARAMS,
        "estimator": ESTIMATOR_PARAMS,
        **{f"controller ({name})": controller_params(entry) for name, entry in BUILTIN_CONTROLLERS.items()},
        "scripted_commander": COMMANDER_PARAMS,
        "recorder": RECORDER_PARAMS,
    }


def test_no_node_declares_a_fault_parameter():
    for node, specs in node_parameter_tables().items():
        names = [s.name for s in specs]
        assert names, node
        assert not [n for n in names if any(w in n for w in FAULT_WORDS)], (node, names)


def test_faults_are_read_per_node_from_the_environment():
    value = faults_variable(estimator={"nan_at_step": 300}, plant={"kill_at_step": 12})[FAULTS_ENV]
    assert parse_faults(value, "estimator") == InjectedFaults(nan_at_step=300)
    assert parse_faults(value, "plant") == InjectedFaults(kill_at_step=12)
    assert parse_faults(value, "controller") == InjectedFaults()
    assert injected_faults("plant", {}) == InjectedFaults(-1, -1, -1)  # a real run: nothing injected


@pytest.mark.parametrize("bad", ["plant.explode_at_step=3", "plant=3", "kill_at_step=3", "plant.kill_at_step=x"])
def test_a_malformed_fault_entry_is_named(bad):
    with pytest.raises(ValueError, match=FAULTS_ENV):
        parse_faults(bad, "plant")
