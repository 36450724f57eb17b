"""``heli-sil train``: the learned estimators trained on the paper's data sets, as ``make train`` does
(:mod:`heli_estimator.train`), or with ``--data`` on a rig's own bags (docs/decisions.md#rig-training):

    heli-sil train --data BAG [BAG ...] --model-file rig.yaml --out DIR
        [--sensors PRESET | --counts-per-rev THETA PSI] [--split auto|bag|blocks] [--reference rts|savgol]
        [--model cnn|mlp|dnn|all] [--axis theta|psi|both] [--max-steps N] [--patience N] [--lrs ...] ...

What it does, in order:

1. reads every bag's ``/heli/measurement`` and nothing else (:func:`heli_estimator.rig_data.read_rig_bag`), its
   Ts (all the same) and the sensor model its recorded scenario names; a bag that does not say needs
   ``--sensors`` or ``--counts-per-rev``;
2. computes the targets β = B·γ̇ without plant truth: B from the model file, γ̇ from the offline reference
   (an RTS smoother on the model over the whole bag, :mod:`heli_estimator.core.offline_reference`);
3. splits the bags into DTR / DTE (by bag from three bags on, else by contiguous blocks; the validation split of
   DTR is ``make train``'s) and writes the data sets, what was done, and the reference's own error measured on
   simulated bags of the model (:func:`heli_sim.reference_error.measure_reference_error`) into ``DIR/data/``;
4. trains with the same loop and budget rules as ``make train`` (the same defaults; ``--max-steps`` etc. as
   there) and writes one checkpoint per model and axis into ``DIR`` under the name of the bags' sensor preset
   and Ts (``cnn_theta_custom.pt``, ``cnn_theta_realistic.pt`` …), each recording the model file (name, file,
   sha256 of its content, values), the sensor model, Ts, the split and the reference with its measured error.

A learned estimator with ``model_dir: DIR`` then picks them for runs with those sensors and Ts
(:mod:`heli_estimator.core.checkpoint_selection`). Bad input (a bag without the measurement, mixed Ts, a missing
or invalid model file, sensors that nobody states): one line, exit 3. Without ``--data`` the command is
``python -m heli_estimator.train``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from heli_common.command_line import parse_args, prog
from heli_common.model_file import ModelFileError, RigModel, read_model
from heli_common.sensing import SENSOR_FAMILY_RANDOMISED, SENSOR_PRESETS, SensorConfig, sensor_config
from heli_common.timing import same_ts
from heli_estimator.core.dataset import save_dataset, sensors_meta
from heli_estimator.core.smoother import METHOD_RTS, METHODS, SmootherSettings
from heli_estimator.rig_data import (
    SPLIT_AUTO,
    SPLITS,
    RigDataError,
    bags_sensors,
    bags_ts_s,
    read_rig_bag,
    rig_dataset,
    split_rig_datasets,
)
from heli_sim.reference_error import DEFAULT_CHECK_DURATION_S, measure_reference_error

EXIT_BAD_INPUT = 3
DATA_DIR = "data"
REFERENCE_ERROR_JSON = "reference_error.json"
RIG_DATA_JSON = "rig_data.json"
RIG_ONLY = ("model_file", "counts_per_rev", "split", "reference", "reference_check_s")


def parser() -> argparse.ArgumentParser:
    """``heli_estimator.train``'s options (the budget, the models) and the rig's."""
    from heli_estimator.train import parser as training_parser

    ap = training_parser()
    ap.prog = prog("python -m heli_sim.rig_training")
    ap.description = "train the learned estimators (CNN, MLP, DNN): on the paper's data sets, or on a rig's bags"
    rig = ap.add_argument_group("on a rig's own bags (docs/decisions.md#rig-training)")
    rig.add_argument("--data", nargs="+", default=None, metavar="BAG", help="the rig's bag directories")
    rig.add_argument("--model-file", default=None, help="the rig's model file (heli-sil identify writes one)")
    rig.add_argument(
        "--counts-per-rev",
        nargs=2,
        type=int,
        default=None,
        metavar=("THETA", "PSI"),
        help="the encoders' counts per revolution, when the bags do not record their sensors (or --sensors)",
    )
    rig.add_argument("--split", choices=list(SPLITS), default=SPLIT_AUTO, help="DTR / DTE by bag or by blocks")
    rig.add_argument("--reference", choices=list(METHODS), default=METHOD_RTS, help="the offline reference")
    rig.add_argument(
        "--reference-check-s",
        type=float,
        default=DEFAULT_CHECK_DURATION_S,
        help="length of each simulated check run of the reference's error (0: not measured)",
    )
    ap.set_defaults(sensors=None, ts=None)  # with --data: from the bags unless given
    return ap


def _fail(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return EXIT_BAD_INPUT


def model_record(path: Path, model: RigModel) -> dict[str, Any]:
    """What a checkpoint records of the model file: its name, file, content hash and values."""
    return {
        "name": model.name,
        "file": str(path),
        "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
        "input_unit": model.input_unit,
        "values": model.values(),
        "intervals95": {k: list(v) for k, v in model.intervals95.items()},
    }


def _given_sensors(args: argparse.Namespace) -> SensorConfig | None:
    if args.sensors and args.counts_per_rev:
        raise RigDataError("give --sensors or --counts-per-rev, not both")
    if args.sensors:
        if len(args.sensors) != 1 or args.sensors[0] == SENSOR_FAMILY_RANDOMISED:
            raise RigDataError(f"--sensors with --data names the bags' one sensor preset {sorted(SENSOR_PRESETS)}")
        return SENSOR_PRESETS[args.sensors[0]]
    if args.counts_per_rev:
        theta, psi = args.counts_per_rev
        try:
            return sensor_config(
                {"theta": {"counts_per_rev": theta}, "psi": {"counts_per_rev": psi}}, "--counts-per-rev"
            )
        except ValueError as exc:
            raise RigDataError(str(exc)) from None
    return None


def train_on_bags(args: argparse.Namespace) -> int:
    """The ``--data`` path (module docstring); 0, or 3 with one line for bad input."""
    if not args.model_file:
        return _fail("--data needs --model-file (the rig's model: B and the smoother's dynamics)")
    if not args.out:
        return _fail("--data needs --out DIR (the rig's model directory; the shipped models stay as they are)")
    model_path = Path(args.model_file)
    try:
        model = read_model(model_path)
        bags = [read_rig_bag(b) for b in args.data]
        ts_s = bags_ts_s(bags)
        if args.ts and (len(args.ts) != 1 or not same_ts(args.ts[0], ts_s)):
            raise RigDataError(f"--ts {args.ts} but the bags have Ts = {ts_s:g} s")
        sensors = bags_sensors(bags, _given_sensors(args))
        settings = SmootherSettings(method=args.reference)
        record = model_record(model_path, model)
        built = [rig_dataset(b, model, sensors, settings=settings, extra_meta={"model_file": record}) for b in bags]
        train_sets, test_sets, split = split_rig_datasets([d for d, _ in built], args.split)
    except (ModelFileError, RigDataError) as exc:
        return _fail(str(exc))
    if sensors.preset == SENSOR_FAMILY_RANDOMISED:  # not a sensor model a bag can have
        return _fail("the bags' sensors cannot be 'randomised'")
    import torch

    from heli_estimator.core.model import KINDS
    from heli_estimator.core.narx import AXES
    from heli_estimator.train import train_datasets
    from heli_estimator.training_summary import SUMMARY_MD, summarize

    torch.set_num_threads(args.threads)
    out_dir = Path(args.out)
    data_dir = out_dir / DATA_DIR
    data_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    measured: dict[str, Any] = {"skipped": "--reference-check-s 0"}
    if args.reference_check_s > 0:
        try:
            measured = measure_reference_error(model, sensors, ts_s, settings, duration_s=args.reference_check_s)
        except ValueError as exc:  # e.g. a Ts the simulated plant cannot run (not a multiple of 1 ms)
            measured = {"skipped": f"not measured: {exc}"}
    for which, sets in (("dtr", train_sets), ("dte", test_sets)):
        for dataset in sets:
            save_dataset(dataset, data_dir / f"{which}_{dataset.meta['name'].replace(':', '_')}.npz")
    (data_dir / REFERENCE_ERROR_JSON).write_text(json.dumps(measured, indent=2) + "\n", encoding="utf-8")
    reference = built[0][1].describe()
    described = {
        "bags": [str(b.path) for b in bags],
        "ts_s": ts_s,
        "sensors": sensors_meta(sensors),
        "split": split,
        "model_file": record,
        "reference": reference,
        "train": [d.meta["name"] for d in train_sets],
        "test": [d.meta["name"] for d in test_sets],
    }
    (data_dir / RIG_DATA_JSON).write_text(json.dumps(described, indent=2) + "\n", encoding="utf-8")
    kinds = list(KINDS) if args.model == "all" else [args.model]
    axes = list(AXES) if args.axis == "both" else [args.axis]
    rows = train_datasets(
        args,
        out_dir,
        train_sets,
        test_sets,
        sensors.preset,
        ts_s,
        kinds,
        axes,
        sensors=sensors_meta(sensors),
        params=model.params.as_dict(),
        target_friction={"theta": model.params.b_theta_nms_rad, "psi": model.params.b_psi_nms_rad},
        extra={
            "model_file": record,
            "reference": {**reference, "measured_error": measured, "split": split},
        },
    )
    summarize(out_dir, None, figure=False)
    print((out_dir / SUMMARY_MD).read_text(encoding="utf-8"))
    print(
        f"trained {len(rows)} networks on {len(bags)} bag(s) of {model.name!r} in {time.perf_counter() - t0:.0f} s; "
        f"the data sets and the reference's measured error are in {data_dir}; use them with "
        f"estimator option model_dir: {out_dir}"
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int | dict[str, Any]:
    """``heli-sil train`` (module docstring)."""
    ap = parser()
    args = parse_args(ap, argv)
    if args.data is None:
        given = [f"--{name.replace('_', '-')}" for name in RIG_ONLY if getattr(args, name) != ap.get_default(name)]
        if given:
            ap.error(f"{', '.join(given)} need(s) --data")
        from heli_estimator.train import main as train_main

        return train_main(argv)
    return train_on_bags(args)


if __name__ == "__main__":
    result = main()
    sys.exit(result if isinstance(result, int) else 0)
