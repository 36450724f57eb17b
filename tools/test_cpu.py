#!/usr/bin/env python3
"""The most expensive tests by CPU time, from a run with ``HELI_TEST_CPU_DIR=DIR`` (tests/conftest.py):

    HELI_TEST_CPU_DIR=runs/test-cpu make test && python tools/test_cpu.py runs/test-cpu [--top 25]

Per test: CPU s (the test process and its reaped children), wall s; then the totals and the share of the top
rows, and the CPU per test file. Module-scoped fixtures count in the first test that uses them.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dir", type=Path)
    parser.add_argument("--top", type=int, default=25)
    args = parser.parse_args(argv)
    rows = [json.loads(line) for f in sorted(args.dir.glob("*.jsonl")) for line in f.read_text().splitlines()]
    if not rows:
        print(f"test_cpu: no rows in {args.dir}", file=sys.stderr)
        return 3
    rows.sort(key=lambda r: -r["cpu_s"])
    total_cpu, total_wall = sum(r["cpu_s"] for r in rows), sum(r["wall_s"] for r in rows)
    print(f"{len(rows)} tests: {total_cpu:.0f} CPU s, {total_wall:.0f} wall s (summed over workers)")
    print(f"{'CPU s':>8} {'wall s':>8}  test")
    for r in rows[: args.top]:
        print(f"{r['cpu_s']:8.1f} {r['wall_s']:8.1f}  {r['test']}")
    top = sum(r["cpu_s"] for r in rows[: args.top])
    print(f"top {args.top}: {top:.0f} CPU s ({100 * top / total_cpu:.0f} %)")
    by_file: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0])
    for r in rows:
        entry = by_file[r["test"].split("::")[0]]
        entry[0] += r["cpu_s"]
        entry[1] += r["wall_s"]
    print(f"\n{'CPU s':>8} {'wall s':>8}  file")
    for name, (cpu, wall) in sorted(by_file.items(), key=lambda kv: -kv[1][0])[: args.top]:
        print(f"{cpu:8.1f} {wall:8.1f}  {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
