"""A plant's command safety without ROS (heli_plant.core.safety, on a fake clock): the watchdog's bound, that it
arms with the first command, that the plant's own lateness is not the controller's, the e-stop within one period,
the zero-PWM latch; the external plant's measurement rules (heli_plant.core.external); the scenario's
``plant: {external: true}`` and ``timeouts.watchdog_s``, one line per mistake."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from heli_plant.core.external import RATE_MIN_SAMPLES, MeasurementCheck
from heli_plant.core.safety import (
    EXIT_ESTOP,
    EXIT_WATCHDOG,
    KIND_ESTOP,
    KIND_WATCHDOG,
    ZERO_PWM,
    CommandSafety,
    CommandWatchdog,
    watchdog_bound_s,
)
from heli_sim.scenario import ScenarioError, load_scenario
from heli_sim.scenario_run import run_inprocess

TS = 0.01
U = (12.5, -3.0)
SCENARIOS = Path(__file__).resolve().parents[1] / "bringup" / "scenarios"
RIG = Path(__file__).resolve().parents[1] / "examples" / "rig_emulator" / "rig_cnn.yaml"


class Loop:
    """A plant on a fake clock, as heli-sil's realtime plant steps: at each tick of its clock it integrates every
    period that is due ([t_k, t_k+1) with the command held) and publishes Measurement(k+1) after each."""

    def __init__(self, safety: CommandSafety):
        self.safety = safety
        self.step = 0
        self.applied: list[tuple[float, float]] = []
        self.stops = []
        self.safety.measurement(0)  # Measurement(0) at the start

    def tick(self, now: float, periods: int = 1, u: tuple[float, float] = U) -> None:
        self.safety.begin_tick()
        for _ in range(periods):
            applied, stop = self.safety.apply(u, self.step, now)
            self.applied.append(applied)
            if stop is not None:
                self.stops.append(stop)
            self.step += 1
            self.safety.measurement(self.step)

    def run(self, n: int, answer_until: int, latency_s: float = 0.002, lateness_s: float = 0.0) -> None:
        """n periods, one per tick; the controller answers Measurement(k) after ``latency_s`` for k < answer_until;
        every tick ``lateness_s`` behind its schedule."""
        for k in range(self.step, self.step + n):
            if k < answer_until:
                self.safety.command(k, k * TS + lateness_s + latency_s)
            self.tick((k + 1) * TS + lateness_s)


def test_the_bound_is_two_periods_unless_given():
    assert watchdog_bound_s(0.0, TS) == pytest.approx(2 * TS)
    assert watchdog_bound_s(0.5, TS) == 0.5
    assert CommandWatchdog(2 * TS, TS).periods == 2 and CommandWatchdog(0.025, TS).periods == 3
    with pytest.raises(ValueError):
        CommandWatchdog(0.0, TS)


def test_a_controller_that_answers_every_step_never_trips_it():
    loop = Loop(CommandSafety(watchdog_bound_s(0.0, TS), TS))
    loop.run(500, answer_until=500)
    assert not loop.stops and loop.applied == [U] * 500


@pytest.mark.parametrize(("latency", "lateness"), [(0.0005, 0.0), (0.008, 0.0), (0.002, 0.009), (0.009, 0.009)])
def test_a_dead_controller_gets_zero_pwm_from_two_periods_after_its_last_command(latency, lateness):
    """Killed after Command(j): the periods from t_j + 2·Ts on are integrated with zero, whatever the latency of
    its answers and the plant's own lateness; the stop says so."""
    loop = Loop(CommandSafety(watchdog_bound_s(0.0, TS), TS))
    loop.run(60, answer_until=41, latency_s=latency, lateness_s=lateness)  # the last command is Command(40)
    (stop,) = loop.stops
    assert stop.kind == KIND_WATCHDOG and stop.exit_code == EXIT_WATCHDOG and stop.last_command_step == 40
    assert stop.step == 40 + 2, stop  # zero from t_42 = t_40 + 2·Ts
    assert loop.applied[: stop.step] == [U] * stop.step and set(loop.applied[stop.step :]) == {ZERO_PWM}
    assert stop.command_age_s == pytest.approx(3 * TS - latency)  # its arrival to the tick that stopped it
    assert "no valid command within 20.0 ms (2 periods unanswered" in stop.reason and "Command(40)" in stop.reason


def test_one_missed_deadline_holds_the_command_and_does_not_trip():
    safety = CommandSafety(watchdog_bound_s(0.0, TS), TS)
    loop = Loop(safety)
    for k in range(100):
        if k != 50:  # Command(50) never comes: its period is held with Command(49), then Command(51) arrives
            safety.command(k, k * TS + 0.002)
        loop.tick((k + 1) * TS)
    assert not loop.stops and loop.applied == [U] * 100


@pytest.mark.parametrize("answered_first", [True, False])
def test_the_plants_own_lateness_is_not_the_controllers(answered_first):
    """The plant starved for 50 ms after publishing Measurement(21): its next tick catches up five periods at
    once, publishing each measurement just before integrating the next. Whether the controller's answer to
    Measurement(21) is taken before that tick or after it, no period trips: what the plant published in this
    tick the controller could not answer yet."""
    safety = CommandSafety(watchdog_bound_s(0.0, TS), TS)
    loop = Loop(safety)
    loop.run(21, answer_until=21)
    late = 21 * TS + 0.05
    if answered_first:
        safety.command(21, late)
    loop.tick(late, periods=5)
    if not answered_first:
        safety.command(21, late + 0.0005)
    safety.command(25, late + 0.004)  # the burst answered within the next period
    loop.run(40, answer_until=100)
    assert not loop.stops and loop.applied == [U] * loop.step


def test_a_controller_that_does_not_answer_a_catch_ups_measurements_within_a_tick_trips_it():
    safety = CommandSafety(watchdog_bound_s(0.0, TS), TS)
    loop = Loop(safety)
    loop.run(21, answer_until=21)
    loop.tick(0.26, periods=5)  # a catch-up: Measurement(22..26) published at one tick
    safety.command(21, 0.261)  # the answer to the measurement before it
    assert not loop.stops
    safety.command(25, 0.265)  # the burst answered but its newest: one unanswered, no trip
    loop.tick(0.27)
    assert not loop.stops
    loop.tick(0.28)  # Measurement(26) and (27) unanswered at earlier ticks
    (stop,) = loop.stops
    assert stop.step == 27 and stop.last_command_step == 25


def test_it_arms_with_the_first_command():
    loop = Loop(CommandSafety(watchdog_bound_s(0.0, TS), TS))
    loop.run(300, answer_until=0)  # no controller yet: zero applied anyway, nothing to guard
    assert not loop.stops and set(loop.applied) == {U}  # the caller's command (zero on a plant before any)


def test_an_estop_applies_zero_from_the_next_period_and_holds_it():
    safety = CommandSafety(watchdog_bound_s(0.0, TS), TS)
    loop = Loop(safety)
    loop.run(30, answer_until=30)
    safety.request_estop("operator")
    safety.request_estop("a second one")  # the first reason is kept
    assert safety.estop_pending
    safety.command(30, 30 * TS + 0.001)
    loop.tick(31 * TS)
    (stop,) = loop.stops
    assert stop.kind == KIND_ESTOP and stop.exit_code == EXIT_ESTOP and stop.step == 30
    assert stop.reason == "e-stop: operator" and not safety.estop_pending
    safety.command(31, 31 * TS + 0.001)  # held: a command after the stop changes nothing
    loop.run(5, answer_until=5)
    assert set(loop.applied[30:]) == {ZERO_PWM} and len(loop.stops) == 1
    assert "applies zero PWM from step 30" in stop.line("plant")


# ------------------------------------------------------------------------------------- external plant
def _values(**changed: float) -> dict[str, float]:
    base = dict.fromkeys(
        ("theta_rad", "psi_rad", "u_theta_pwm", "u_psi_pwm", "tau_theta_nominal_nm", "tau_psi_nominal_nm"), 0.1
    )
    return base | changed


def test_a_plant_that_keeps_the_contract_passes_every_check():
    check = MeasurementCheck(TS, realtime=True)
    for k in range(400):
        assert check.check(k, k * TS, _values(), 10.0 + k * TS * 1.01) == ""


@pytest.mark.parametrize(
    ("step", "stamp", "values", "wall", "says"),
    [
        (1, 0.002, _values(), 0.002, "stamped 0.002000 s (a period of 2.000 ms), not step·Ts = 0.010000 s"),
        (1, TS, _values(theta_rad=math.nan), TS, "theta_rad = nan: every number must be finite"),
        (1, TS, _values(u_psi_pwm=math.inf), TS, "u_psi_pwm = inf"),
        (2, 2 * TS, _values(), TS, "Measurement(2) arrived after step 0"),
    ],
)
def test_a_broken_rule_is_one_line_naming_it(step, stamp, values, wall, says):
    check = MeasurementCheck(TS, realtime=True)
    assert check.check(0, 0.0, _values(), 0.0) == ""
    problem = check.check(step, stamp, values, wall)
    assert says in problem and "\n" not in problem, problem


def test_a_plant_stamping_the_scenarios_ts_but_sampling_faster_fails_on_the_wall_clock():
    check = MeasurementCheck(TS, realtime=True)
    problems = [check.check(k, k * TS, _values(), k * 0.002) for k in range(400)]  # 2 ms of wall per sample
    first = next(p for p in problems if p)
    assert "one every 2.000 ms: it runs at another rate than the scenario's Ts = 10 ms" in first, first
    assert problems.index(first) >= RATE_MIN_SAMPLES
    lockstep = MeasurementCheck(TS, realtime=False)  # a lockstep simulator runs as fast as it can
    assert not any(lockstep.check(k, k * TS, _values(), k * 1e-4) for k in range(400))


# ----------------------------------------------------------------------------------------- scenarios
def test_an_external_plant_scenario():
    s = load_scenario(RIG)
    assert s.external_plant is not None and s.external_plant.name == "rig_emulator" and not s.external_plant.truth
    assert s.mode == "realtime" and s.plant_node["watchdog_s"] == 0.0
    with pytest.raises(ValueError, match="plant 'rig_emulator' is an external node: it runs only in the graph"):
        run_inprocess(s.config)
    from heli_sim.batched import unsupported_reason

    assert "external node" in (unsupported_reason(s.config) or "")


def test_making_a_shipped_scenarios_plant_external_replaces_its_plant_section():
    s = load_scenario(SCENARIOS / "case2_feedforward_cnn.yaml", {"plant.external": True, "plant.name": "my_rig"})
    assert s.external_plant is not None and s.external_plant.name == "my_rig"
    assert s.mapping()["plant"] == {"external": True, "name": "my_rig"}  # disturbance_case went with it


def test_the_watchdog_bound_reaches_the_plant():
    s = load_scenario(SCENARIOS / "case2_feedforward_cnn.yaml", {"timeouts.watchdog_s": 0.05, "mode": "realtime"})
    assert s.plant_node["watchdog_s"] == 0.05


@pytest.mark.parametrize(
    ("overrides", "says"),
    [
        ({"plant": {"external": True, "k_pp": 1.0}}, "field(s) ['plant.k_pp']: an external plant takes its parameters"),
        ({"plant": {"external": "yes"}}, "field 'plant.external' must be true or false"),
        ({"plant": {"external": True, "name": "My Rig"}}, "field 'plant.name' must be a node name"),
        ({"plant": {"external": True, "truth": 1}}, "field 'plant.truth' must be true or false"),
        ({"plant": {"external": True}, "actuators": {"preset": "realistic"}}, "field 'actuators': an external plant"),
        ({"plant": {"external": True}, "estimator": "truth"}, "estimator 'truth' reads /heli/plant_truth"),
        ({"plant": {"external": True}, "shadow_estimators": ["truth"]}, "field 'shadow_estimators[0]'"),
        ({"timeouts": {"watchdog_s": -1.0}}, "field 'timeouts.watchdog_s' = -1.0 is below its minimum"),
        ({"plant": {"watchdog_s": 0.1}}, "field 'plant.watchdog_s' is set by the bringup"),
    ],
)
def test_a_mistake_is_one_line_naming_the_field(overrides, says):
    with pytest.raises(ScenarioError) as err:
        load_scenario(SCENARIOS / "case2_feedforward_cnn.yaml", overrides)
    assert says in str(err.value) and "\n" not in str(err.value), str(err.value)


def test_an_external_plant_with_truth_may_feed_the_truth_oracle():
    s = load_scenario(SCENARIOS / "case2_feedforward_truth.yaml", {"plant": {"external": True, "truth": True}})
    assert s.external_plant is not None and s.external_plant.truth
