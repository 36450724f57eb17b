"""``heli-sil``: one command line with verbs, the way ``ros2`` has them.

    heli-sil run SCENARIO [--estimator NAME] ...     one scenario through the ROS graph
    heli-sil replay BAG --estimator NAME ...         a recorded bag into other estimators
    heli-sil report BAG... --out DIR                 metrics, tables and figures from bags
    heli-sil train [--model cnn] ...                 train the learned estimators
    heli-sil data [--out DIR] ...                    generate the identification data sets
    heli-sil bench [--steps N]                       lockstep speed against the transport floor
    heli-sil sweep run SWEEP.yaml | sweep report DIR  hundreds of runs, results table, statistics
    heli-sil bag info DIR | bag recover DIR          inspect / repair a rosbag2 directory
    heli-sil topic list | echo TOPIC | hz TOPIC      look at a running graph (ros2cli stand-in)

Each verb takes ``--help``. Every verb is also a module with ``python -m`` (listed by ``heli-sil --help``).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable

# verb -> (module with a main(argv) -> int, one line of help)
VERBS: dict[str, tuple[str, str]] = {
    "run": ("heli_bringup.run", "run one scenario through the ROS graph"),
    "replay": ("heli_bringup.replay", "replay a recorded bag into other estimators"),
    "report": ("heli_analysis.report", "metrics, tables and figures from bags"),
    "train": ("heli_estimator.train", "train the learned estimators (CNN, MLP, DNN)"),
    "data": ("heli_sim.identification", "generate the identification data sets DTR / DTE"),
    "bench": ("heli_bringup.bench", "lockstep speed against the bare transport"),
    "sweep": ("heli_sweep.cli", "a sweep file: run (batched, in-process, graph; local or Dask) | report DIR"),
    "topic": ("heli_bringup.topic_tools", "topic list | echo | hz on the running graph (ros2cli stand-in)"),
}
# `bag` has verbs of its own.
BAG_VERBS: dict[str, tuple[str, str]] = {
    "info": ("heli_bringup.bag_info", "what ros2 bag info prints"),
    "recover": ("heli_bringup.bag_recover", "rebuild a bag whose recorder died (index, summary, metadata)"),
}


def usage(verbs: dict[str, tuple[str, str]], prog: str) -> str:
    width = max(len(v) for v in verbs) + 2
    lines = [f"usage: {prog} VERB [ARGS...]   ({prog} VERB --help for a verb's options)", "", "verbs:"]
    lines += [f"  {verb:<{width}s}{text}   [python -m {module}]" for verb, (module, text) in verbs.items()]
    if prog == "heli-sil":
        lines.append(f"  {'bag':<{width}s}info | recover: inspect or repair a rosbag2 directory")
    return "\n".join(lines)


def _entry(module: str) -> Callable[[list[str]], object]:
    return importlib.import_module(module).main


def dispatch(argv: list[str], verbs: dict[str, tuple[str, str]], prog: str) -> int:
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage(verbs, prog))
        return 0
    verb, rest = argv[0], argv[1:]
    if prog == "heli-sil" and verb == "bag":
        return dispatch(rest, BAG_VERBS, "heli-sil bag")
    if verb not in verbs:
        print(f"{prog}: unknown verb {verb!r}\n\n{usage(verbs, prog)}", file=sys.stderr)
        return 2
    result = _entry(verbs[verb][0])(rest)
    return result if isinstance(result, int) else 0  # some mains return their result object (train)


def main(argv: list[str] | None = None) -> int:
    return dispatch(list(sys.argv[1:] if argv is None else argv), VERBS, "heli-sil")


if __name__ == "__main__":
    sys.exit(main())
