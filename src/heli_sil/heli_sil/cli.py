"""``heli-sil``: one command line with verbs, the way ``ros2`` has them.

    heli-sil run SCENARIO [--estimator NAME] [--set KEY=VALUE] ...   one scenario through the ROS graph
    heli-sil replay BAG --estimator NAME [--set KEY=VALUE] ...       a recorded bag into other estimators
    heli-sil report BAG... --out DIR                 metrics, tables and figures from bags
    heli-sil train [--model cnn] ...                 train the learned estimators
    heli-sil train --data BAG... --model-file M --out DIR   ... on a rig's own bags
    heli-sil data [--out DIR] ...                    generate the identification data sets
    heli-sil identify BAG... --out MODEL.yaml        a rig's model (eq. (6) + rotor lag) from its bags
    heli-sil bench [--steps N]                       lockstep speed against the transport floor
    heli-sil sweep run SWEEP.yaml | sweep report DIR  hundreds of runs, results table, statistics
    heli-sil tune TUNE.yaml [--out DIR] [--trials N]  tune a controller on validation plants (Optuna)
    heli-sil bag info DIR | bag recover DIR          inspect / repair a rosbag2 directory
    heli-sil topic list | echo TOPIC | hz TOPIC      look at a running graph (ros2cli stand-in)
    heli-sil param get | set | describe NODE NAME    a node's parameters, live (ros2cli stand-in)
    heli-sil view BAG [--port 8765]                  a bag to Foxglove / PlotJuggler (live: run --view)
    heli-sil estop [--domain-id N] [--reason TEXT]   e-stop: the running graph's plant applies zero PWM

Each verb takes ``--help``; usage and error lines name it as typed (``heli-sil run``). Every verb is also a
module with ``python -m`` (listed by ``heli-sil --help``). The verbs are loaded by name when called, so that
``heli-sil --help`` and shell completion (argcomplete: ``eval "$(register-python-argcomplete heli-sil)"``) stay
quick; this package sits above every layer and may load any of them.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable
from dataclasses import dataclass

from heli_common.command_line import complete, completing, exit_command, invoked_as

PROG = "heli-sil"


@dataclass(frozen=True)
class Verb:
    """A verb: the module and function that take its arguments (``main(argv) -> int``), one line of help, and
    the same command without the dispatcher (default ``python -m <module>``)."""

    module: str
    help: str
    function: str = "main"
    command: str = ""
    exit_at_once: bool = False  # run from the command line: no interpreter finalisation after it returns


VERBS: dict[str, Verb] = {
    # A run's bringup has reaped its node processes and written its files when main returns: what is left is
    # the interpreter's finalisation, 0.5-1.2 s (heli_common.command_line.exit_command).
    "run": Verb("heli_bringup.run", "run one scenario through the ROS graph", exit_at_once=True),
    "replay": Verb("heli_bringup.replay", "replay a recorded bag into other estimators", exit_at_once=True),
    "report": Verb("heli_analysis.report", "metrics, tables and figures from bags"),
    "train": Verb(
        "heli_sim.rig_training", "train the learned estimators (CNN, MLP, DNN); --data BAG...: on a rig's bags"
    ),
    "data": Verb("heli_sim.identification", "generate the identification data sets DTR / DTE"),
    "identify": Verb("heli_sim.identify_cli", "fit eq. (6) and the rotor lag to recorded bags: a rig's model file"),
    "bench": Verb("heli_bringup.bench", "lockstep speed against the bare transport"),
    "topic": Verb("heli_bringup.topic_tools", "topic list | echo | hz on the running graph (ros2cli stand-in)"),
    "param": Verb("heli_bringup.param_tools", "param get | set | describe on a running node (ros2cli stand-in)"),
    "view": Verb("heli_bringup.view", "serve a recorded bag to Foxglove / PlotJuggler (Foxglove WebSocket)"),
    "estop": Verb("heli_bringup.estop", "e-stop the running graph: its plant applies zero PWM, the run stops"),
    "tune": Verb("heli_sweep.tune", "tune a controller's options on validation plants (Optuna TPE, resumable)"),
}
# Verbs with verbs of their own.
GROUPS: dict[str, tuple[str, dict[str, Verb]]] = {
    "sweep": (
        "a sweep file: run (batched, in-process, graph; local or Dask) | report DIR",
        {
            "run": Verb("heli_sweep.cli", "run a sweep file (resumable)", "run_main", "python -m heli_sweep run"),
            "report": Verb("heli_sweep.report", "the statistics and figures of a sweep directory"),
        },
    ),
    "bag": (
        "info | recover: inspect or repair a rosbag2 directory",
        {
            "info": Verb("heli_bringup.bag_info", "what ros2 bag info prints"),
            "recover": Verb("heli_bringup.bag_recover", "rebuild a bag whose recorder died (index, summary, metadata)"),
        },
    ),
}


def usage(verbs: dict[str, Verb], prog: str, groups: dict[str, tuple[str, dict[str, Verb]]] | None = None) -> str:
    groups = groups or {}
    width = max(len(v) for v in [*verbs, *groups]) + 2
    lines = [f"usage: {prog} VERB [ARGS...]   ({prog} VERB --help for a verb's options)", "", "verbs:"]
    for verb, entry in verbs.items():
        lines.append(f"  {verb:<{width}s}{entry.help}   [{entry.command or f'python -m {entry.module}'}]")
    lines += [f"  {verb:<{width}s}{text}" for verb, (text, _) in groups.items()]
    return "\n".join(lines)


def _entry(verb: Verb) -> Callable[[list[str]], object]:
    return getattr(importlib.import_module(verb.module), verb.function)


def parser() -> argparse.ArgumentParser:
    """The verbs (and the verbs of each group) as an argparse tree, without their options: what completes the
    first words of a command line."""
    top = argparse.ArgumentParser(prog=PROG, description=(__doc__ or "").splitlines()[0])
    sub = top.add_subparsers(dest="verb")
    for verb, entry in VERBS.items():
        sub.add_parser(verb, help=entry.help, add_help=False)
    for group, (text, verbs) in GROUPS.items():
        inner = sub.add_parser(group, help=text).add_subparsers(dest="group_verb")
        for verb, entry in verbs.items():
            inner.add_parser(verb, help=entry.help, add_help=False)
    return top


def _complete() -> int:
    """Shell completion: the verb (and a group's verb) from this table; a verb's options from its own parser,
    loaded for that verb alone."""
    import os

    from argcomplete import split_line

    words = split_line(os.environ.get("COMP_LINE", ""), int(os.environ.get("COMP_POINT", "0")))[3]
    words = words[int(os.environ.get("_ARGCOMPLETE", "1")) - 1 :]  # from the command's own word on
    path: list[str] = []
    verbs: dict[str, Verb] = VERBS
    rest = words[1:]
    if rest and rest[0] in GROUPS:
        path, verbs, rest = [rest[0]], GROUPS[rest[0]][1], rest[1:]
    if not rest or rest[0] not in verbs:
        complete(parser())  # the cursor is on a verb: exits
        return 1
    with invoked_as(" ".join([PROG, *path, rest[0]])):
        _entry(verbs[rest[0]])([])  # its parser completes and exits
    return 1  # a verb that does not complete (never run it for real here)


def dispatch(
    argv: list[str],
    verbs: dict[str, Verb],
    prog: str,
    groups: dict[str, tuple[str, dict[str, Verb]]] | None = None,
    command_line: bool = False,
) -> int:
    """Run the verb ``argv`` names. ``command_line``: the process is this command (``heli-sil ...``), so a verb
    that is ``exit_at_once`` ends the process as soon as it returns."""
    groups = groups or {}
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage(verbs, prog, groups))
        return 0
    verb, rest = argv[0], argv[1:]
    if verb in groups:
        return dispatch(rest, groups[verb][1], f"{prog} {verb}", command_line=command_line)
    if verb not in verbs:
        print(f"{prog}: unknown verb {verb!r}\n\n{usage(verbs, prog, groups)}", file=sys.stderr)
        return 2
    with invoked_as(f"{prog} {verb}"):
        result = _entry(verbs[verb])(rest)
    code = result if isinstance(result, int) else 0  # some mains return their result object (train)
    if command_line and verbs[verb].exit_at_once:
        exit_command(code)
    return code


def main(argv: list[str] | None = None) -> int:
    if argv is None and completing():
        return _complete()
    return dispatch(list(sys.argv[1:] if argv is None else argv), VERBS, PROG, GROUPS, command_line=argv is None)


if __name__ == "__main__":
    sys.exit(main())
