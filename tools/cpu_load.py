"""Run a command while a bounded background load keeps every core busy (``make test-loaded``).

    python tools/cpu_load.py [--workers N] [--limit-s S] -- COMMAND [ARG ...]

Starts ``N`` (default: every core) busy processes — a pure-Python arithmetic loop each, no memory, no files —
then runs COMMAND and returns its exit code. The load is bounded three ways: every worker stops by itself
after ``--limit-s`` seconds, and as soon as this process is gone (it checks its parent every slice, so a
SIGKILL of the wrapper leaves nothing running); and the wrapper stops the workers the moment COMMAND ends
(or fails, or is interrupted). The suite must pass under it as it does idle: a test that breaks here assumes
how fast the machine is.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import subprocess
import sys
import time

SLICE_S = 0.05  # work between two checks of the deadline and the parent


def busy(parent_pid: int, until: float) -> None:
    """Keep one core busy until ``until`` (monotonic) or until ``parent_pid`` is no longer the parent."""
    x = 0
    while time.monotonic() < until and os.getppid() == parent_pid:
        end = time.monotonic() + SLICE_S
        while time.monotonic() < end:
            for i in range(2000):
                x = (x * 31 + i) % 1_000_003


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="tools/cpu_load.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="busy processes (default: the cores)")
    ap.add_argument("--limit-s", type=float, default=3600.0, help="each worker stops by itself after this [s]")
    ap.add_argument("command", nargs=argparse.REMAINDER, help="-- COMMAND [ARG ...]")
    args = ap.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command or args.workers < 1 or not args.limit_s > 0:
        ap.error("give -- COMMAND, --workers >= 1 and --limit-s > 0")
    context = multiprocessing.get_context("fork")  # the workers need nothing but this function
    until = time.monotonic() + args.limit_s
    workers = [context.Process(target=busy, args=(os.getpid(), until), daemon=True) for _ in range(args.workers)]
    for w in workers:
        w.start()
    print(
        f"[cpu_load] {args.workers} busy process(es), {args.limit_s:g} s at most: {' '.join(command)}",
        flush=True,
    )
    t0 = time.monotonic()
    code = 1
    try:
        code = subprocess.call(command)
    except KeyboardInterrupt:
        code = 130
    finally:
        for w in workers:
            w.terminate()
        for w in workers:
            w.join(timeout=5)
        load_ended = all(not w.is_alive() for w in workers)
        stopped = "stopped" if load_ended else "NOT all stopped"
        limit = " (the limit ended the load before the command)" if time.monotonic() > until else ""
        print(f"[cpu_load] command exited {code} after {time.monotonic() - t0:.0f} s under load{limit}; load {stopped}")
    return code


if __name__ == "__main__":
    sys.exit(main())
