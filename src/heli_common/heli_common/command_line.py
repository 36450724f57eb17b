"""What every heli-sil command line shares: the name the user typed, shell completion, and a quick exit.

A verb's parser takes ``prog=prog("python -m heli_bringup.run")``: run as ``heli-sil run`` (the dispatcher
wraps the call in :func:`invoked_as`), usage and error lines say ``heli-sil run``; run as a module, they say
what was typed for that. :func:`parse_args` parses like ``ArgumentParser.parse_args`` and, when the shell
asks for completions (argcomplete sets ``_ARGCOMPLETE``), prints the candidates and exits instead.
:func:`exit_command` ends a command whose work is done without the interpreter's finalisation.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import NoReturn

_INVOKED: list[str] = []  # names given by the dispatcher, innermost last


@contextmanager
def invoked_as(name: str) -> Iterator[None]:
    """Within the block, :func:`prog` answers ``name`` (``heli-sil run``)."""
    _INVOKED.append(name)
    try:
        yield
    finally:
        _INVOKED.pop()


def prog(default: str) -> str:
    """The command name for usage and error lines: the name the dispatcher was called as (``heli-sil run``),
    else a console script's own name (``heli_report``, ``ros2 run heli_analysis heli_report``: installed as
    ``lib/heli_analysis/heli_report``), else ``default`` (``python -m heli_analysis.report``)."""
    if _INVOKED:
        return _INVOKED[-1]
    script = Path(sys.argv[0]) if sys.argv and sys.argv[0] else None
    if script is not None and script.suffix != ".py" and script.parent.name.startswith("heli_"):
        return script.name
    return default


def completing() -> bool:
    """The shell asked for completions (argcomplete's protocol), rather than for a run."""
    return "_ARGCOMPLETE" in os.environ


def complete(parser: argparse.ArgumentParser) -> None:
    """When the shell asks, print the completions of the word under the cursor for ``parser`` and exit; else
    return. The parser's ``prog`` tells how many words of the command line it does not see (``heli-sil bag
    info``: three)."""
    if not completing():
        return
    import argcomplete

    os.environ["_ARGCOMPLETE"] = str(len(parser.prog.split()))
    argcomplete.autocomplete(parser)


def parse_args(parser: argparse.ArgumentParser, argv: Sequence[str] | None = None) -> argparse.Namespace:
    """``parser.parse_args(argv)``, with shell completion first (:func:`complete`)."""
    complete(parser)
    return parser.parse_args(argv)


def add_set_option(ap: argparse.ArgumentParser, what: str = "the scenario's") -> None:
    """``--set KEY=VALUE``, repeatable (the run, the replay and the sweep's base take it alike)."""
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        dest="set",
        help=f"override one of {what} fields: a dotted key, a YAML value (repeatable; applied after the other "
        "options), e.g. --set plant.disturbance_case=3 --set sensors.preset=realistic",
    )


def exit_command(code: int) -> NoReturn:
    """End the process with ``code`` once a command's work is done — its files written and closed, its child
    processes reaped: flush Python's and C's output streams, then leave without the interpreter's
    finalisation (``os._exit``). That finalisation holds nothing of ours and cost a run 0.5-0.7 s after its
    summary, 1.2 s after a fault (the teardown of numpy, numba, rclpy and the rest; docs/decisions.md#start-up).
    No ``atexit`` handler runs: only for commands that register none (``heli-sil run``, ``replay``), never for
    one that may leave a pool or a cluster to be shut down at exit."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe or stream: nothing more can reach it
            pass
    ctypes.CDLL(None).fflush(None)  # what C code (rcutils' logging) wrote through stdio
    os._exit(code)
