"""``make bench``: the wall time of ``heli-sil identify`` on two 120 s bags (issue 24: ≤ 60 s on a 2-core
machine), measured where timings belong (the tests check what identify finds, never how fast).

    python -m heli_bringup.bench_identify [--duration 120] [--rig 1] [--repeat 1] [--out runs/]

Two runs of the shipped identification experiment (two excitations) on a hidden rig
(:func:`heli_sim.identify_rigs.hidden_rig`: ±25 % on every identifiable parameter, its own encoders and rotor
lags) are recorded in process and written as bags holding what a rig records (/heli/measurement,
/heli/command); then ``python -m heli_sim.identify_cli BAG1 BAG2 --out ...`` runs as its own process (what a
user runs: imports, reading the bags, the fit, the report and the model file) after one warm-up on a short
bag (numba's compiled kernels are cached on disk). The row gives the whole command's wall time beside the
budget, and writes ``runs/bench-identify-<time>.json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

from heli_bringup.record_bag import write_record_bag
from heli_common.topics import COMMAND, MEASUREMENT

BUDGET_S = 60.0


def record_bags(duration_s: float, rig_seed: int, root: Path) -> list[Path]:
    """Two bags of the shipped experiment (the shipped steps and the next seed's) on hidden rig ``rig_seed``."""
    from heli_sim.identify_experiment import SHIPPED_SEED, identification_steps
    from heli_sim.identify_rigs import experiment_scenario, hidden_rig, rig_record

    rig = hidden_rig(rig_seed)
    bags = []
    for i in range(2):
        scenario = experiment_scenario(duration_s, identification_steps(seed=SHIPPED_SEED + i))
        bags.append(write_record_bag(rig_record(rig, scenario), root / f"bag{i}", (MEASUREMENT, COMMAND)))
    return bags


def identify_s(bags: list[Path], out: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "heli_sim.identify_cli", *map(str, bags), "--out", str(out), "--quiet"],
        check=True,
        timeout=1800,
    )
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m heli_bringup.bench_identify", description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=120.0, help="length of each bag [s] (default 120)")
    ap.add_argument("--rig", type=int, default=1, help="seed of the hidden rig")
    ap.add_argument("--repeat", type=int, default=1, help="timed identify runs (default 1)")
    ap.add_argument("--out", type=Path, default=Path("runs"), help="directory of the JSON row")
    args = ap.parse_args(argv)
    if args.repeat < 1 or args.duration <= 0:
        print("error: --repeat must be >= 1 and --duration > 0", file=sys.stderr)
        return 3
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        print(f"identify: recording two {args.duration:g} s bags of rig {args.rig} ...", flush=True)
        bags = record_bags(args.duration, args.rig, root)
        warm = record_bags(10.0, args.rig, root / "warm")[:1]
        identify_s(warm, root / "warm" / "m.yaml")
        times = [identify_s(bags, root / f"m{i}.yaml") for i in range(args.repeat)]
    wall = statistics.median(times)
    print("\n| bench | bags | wall [s] | budget [s] |")
    print("|---|---|---|---|")
    print(f"| heli-sil identify | 2 × {args.duration:g} s, Ts 10 ms, RK4 1 ms | {wall:.1f} | {BUDGET_S:g} |")
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"bench-identify-{datetime.now().strftime('%Y%m%d-%H%M%S')}.json"
    path.write_text(
        json.dumps({"duration_s": args.duration, "rig": args.rig, "wall_s": times, "budget_s": BUDGET_S}, indent=2)
        + "\n"
    )
    print(f"(written {path})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
