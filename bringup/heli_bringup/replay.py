"""Replay a recorded bag into one or more estimators (no plant, no controller) and record a new bag.

    heli-sil replay runs/<run>/bag --estimator cnn --shadow mlp --shadow dnn --out runs/replay-x
    heli-sil replay runs/<run>/bag --estimator cnn --set estimator.options.backend=torch --set layout=composed

``--set KEY=VALUE`` sets one of the fields a replay has, named as in a scenario (``estimator``,
``shadow_estimators``, ``executor``, ``layout``, ``timeouts``), validated like a scenario's.

The new bag holds the replayed measurements and plant truth (copied byte for byte) and every estimator's
estimates (the first on /heli/estimate, the rest on /heli/shadow/<name>/estimate), so the analysis can
compare estimators on the same recorded data.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from heli_bringup.graph import NodeProcess, RunPlan, estimator_process, recorder_process
from heli_bringup.supervisor import EXIT_SETUP_FAILED, bag_message_counts, run_scenario
from heli_common import topics
from heli_common.command_line import add_set_option, exit_command, parse_args, prog
from heli_common.execution import LAYOUT_SEPARATE
from heli_common.record import read_scenario
from heli_common.sensing import sensor_config
from heli_common.timing import DEFAULT_TS_S
from heli_estimator.core.registry import needs_truth
from heli_sim.config import EstimatorChoice
from heli_sim.scenario import TIMEOUT_SPECS, ScenarioError, merge_overrides, parse_replay_settings, parse_set
from heli_sim.scenario_models import NOMINAL_SECTION, ModelSectionError, nominal_model


def replay_plan(
    source_bag: Path,
    estimators: list[EstimatorChoice],
    bag_path: Path,
    ts_s: float,
    executor: str = "events",
    layout: str = LAYOUT_SEPARATE,
    timeouts: Mapping[str, Any] | None = None,
) -> RunPlan:
    counts = bag_message_counts(source_bag)
    if topics.MEASUREMENT not in counts:
        raise ScenarioError(f"replay: {source_bag} is not a readable heli-sil bag with {topics.MEASUREMENT}")
    if not estimators:
        raise ScenarioError("replay: name at least one estimator")
    n_steps = counts[topics.MEASUREMENT]
    with_truth = counts.get(topics.PLANT_TRUTH, 0) > 0  # a rig's bag has none (docs/plant.md)
    recorded = {topics.MEASUREMENT: topics.MSG_TYPES[topics.MEASUREMENT]}
    if with_truth:
        recorded[topics.PLANT_TRUTH] = topics.MSG_TYPES[topics.PLANT_TRUTH]
    for choice in estimators:
        if not with_truth and needs_truth(choice.name):
            raise ScenarioError(
                f"replay: estimator {choice.name!r} reads {topics.PLANT_TRUTH}, which {source_bag} does not hold"
            )
    # The estimators see the recorded run's sensors (a learned estimator picks its checkpoint by them) and its
    # nominal model (recorded with a model file's content: docs/decisions.md#plant-and-nominal-model).
    try:
        sensors = sensor_config(source_scenario(source_bag).get("sensors"))
    except ValueError as exc:
        raise ScenarioError(f"replay: {source_bag}: recorded sensors: {exc}") from exc
    try:
        nominal = nominal_model(source_scenario(source_bag).get(NOMINAL_SECTION))
    except ModelSectionError as exc:
        raise ScenarioError(f"replay: {source_bag}: recorded nominal model: {exc}") from exc
    est_nodes = []
    for i, choice in enumerate(estimators):
        node = estimator_process(  # readers: recorder + player
            choice, shadow=i > 0, ts_s=ts_s, readers=2, sensors=sensors, nominal=nominal
        )
        recorded[node.params["output_topic"]] = topics.MSG_TYPES[topics.ESTIMATE]
        est_nodes.append(node)
    source_text = yaml.safe_dump(
        source_scenario(source_bag)
        | {
            "replay_of": str(source_bag),
            "ts_s": ts_s,
            "estimator": {"name": estimators[0].name, "options": dict(estimators[0].options)},
            "shadow_estimators": [{"name": c.name, "options": dict(c.options)} for c in estimators[1:]],
        },
        sort_keys=False,
    )
    player = NodeProcess(
        "player",
        "heli_bringup.player",
        {
            "source_bag": str(source_bag),
            "wait_topics": [n.params["output_topic"] for n in est_nodes],
            "min_subscribers.measurement": 1 + len(est_nodes),
            "min_subscribers.truth": (1 + sum(needs_truth(c.name) for c in estimators)) if with_truth else 0,
        },
    )
    nodes = [recorder_process(bag_path, recorded, n_steps, source_text), *est_nodes, player]
    all_timeouts: dict[str, Any] = {k: spec.default for k, spec in TIMEOUT_SPECS.items()} | dict(timeouts or {})
    names = ", ".join(c.name for c in estimators)
    return RunPlan(
        f"replay-{estimators[0].name}",
        f"replay of {source_bag} ({n_steps} steps) into {names}",
        nodes,
        recorded,
        n_steps,
        ts_s,
        executor,
        all_timeouts,
        source_text,
        driver="player",
        layout=layout,
    )


def source_scenario(source_bag: Path) -> dict:
    """The recorded run's scenario (``scenario.yaml`` beside the bag's metadata), or {}."""
    return read_scenario(source_bag)


def source_ts_s(source_bag: Path) -> float:
    """Ts of the recorded run (from its embedded scenario), default 10 ms."""
    return float(source_scenario(source_bag).get("ts_s", DEFAULT_TS_S))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog=prog("python -m heli_bringup.replay"), description=__doc__.split("\n\n")[0])
    ap.add_argument("source_bag", type=Path)
    ap.add_argument("--estimator", required=True, help="estimator on /heli/estimate")
    ap.add_argument("--shadow", action="append", default=[], help="further estimators (repeatable)")
    ap.add_argument("--out", type=Path, required=True, help="run directory for the new bag")
    add_set_option(ap, "the replay's")
    args = parse_args(ap, argv)
    settings = {"estimator": {"name": args.estimator}, "shadow_estimators": [{"name": n} for n in args.shadow]}
    try:
        resolved = parse_replay_settings(merge_overrides(settings, parse_set(args.set)), "of the replay")
        plan = replay_plan(
            args.source_bag,
            list(resolved.estimators),
            args.out / "bag",
            source_ts_s(args.source_bag),
            executor=resolved.executor,
            layout=resolved.layout,
            timeouts=resolved.timeouts,
        )
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_SETUP_FAILED
    result = run_scenario(plan, args.out)
    print(result.summary(), flush=True)
    return result.exit_code


if __name__ == "__main__":
    exit_command(main())  # no interpreter finalisation after the summary (docs/decisions.md#start-up)
