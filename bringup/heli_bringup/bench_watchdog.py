"""``make bench``: the command watchdog's figure — how long after the controller's last command the plant applies
zero PWM, over N SIGKILLs of the controller in real time (docs/plant.md#stale-command-and-e-stop).

    python -m heli_bringup.bench_watchdog [--kills 10] [--plant heli-sil|emulator] [--ts 0.01] [--seed 25] [--out runs/]

Each trial runs the paper's scheme with the truth oracle (``case2_feedforward_truth``; with the rig emulator
as the plant, the Kalman filter) in real time and SIGKILLs the controller at a seeded step (test-only fault
``controller.kill_at_step``). From the bag: the stamp of the first zero-PWM period minus the stamp of the
last command recorded (simulated time, whole periods: the bound is 2·Ts, more only after a catch-up of a starved
plant), and from the plant's SafetyEvent the wall time from the newest valid command's arrival to the tick
that applied zero (``command_age_s``). Per trial also the exit code (5 expected) and whether the failure line
named the controller. A trial whose watchdog tripped before the kill (the newest command the plant had is older
than the dead controller's last: a late controller on a loaded machine) is counted apart, not in the figure.
The rows go to ``runs/bench-watchdog-<time>.json``; exit 1 when a trial ended otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
from datetime import datetime
from pathlib import Path
from typing import Any

PLANTS = ("heli-sil", "emulator")
SCENARIO = "case2_feedforward_truth"
KILL_STEPS = (100, 300)  # the controller dies at a seeded step in this range
EMULATOR = Path(__file__).resolve().parents[2] / "examples" / "rig_emulator"
EMULATOR_STOP_S = 60.0
EARLY = "late controller, before the kill"


def _trial(plant: str, ts_s: float, kill_step: int, tmp: Path) -> dict[str, Any]:
    from heli_bringup.supervisor import Runner
    from heli_common import topics
    from heli_common.bags import read_bag
    from heli_common.domains import DomainLease
    from heli_common.faults import FAULTS_ENV
    from heli_sim.scenario import load_scenario
    from heli_sim.shipped import shipped_scenario

    duration = (kill_step + 200) * ts_s  # the run would go on well past the kill
    os.environ[FAULTS_ENV] = f"controller.kill_at_step={kill_step}"
    emulator = None
    try:
        if plant == "emulator":
            s = load_scenario(EMULATOR / "rig_cnn.yaml", {"duration_s": duration, "ts_s": ts_s, "estimator": "kalman"})
            lease = DomainLease()  # released for the run to take: a neighbour may take it in between (rare)
            domain = lease.domain_id
            lease.release()
            env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
            cmd = [sys.executable, str(EMULATOR / "rig_emulator_node.py"), "--ros-args", "-p", f"ts_s:={ts_s}"]
            emulator = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            runner = Runner(s, tmp / f"kill-{kill_step}", domain_id=domain, echo=False)
        else:
            s = load_scenario(shipped_scenario(SCENARIO), {"duration_s": duration, "ts_s": ts_s, "mode": "realtime"})
            runner = Runner(s, tmp / f"kill-{kill_step}", echo=False)
        result = runner.run()
    finally:
        os.environ.pop(FAULTS_ENV, None)
        if emulator is not None:
            emulator.send_signal(signal.SIGINT)
            try:
                emulator.wait(EMULATOR_STOP_S)
            except subprocess.TimeoutExpired:
                emulator.kill()
                emulator.wait(EMULATOR_STOP_S)
    row: dict[str, Any] = {
        "kill_step": kill_step,
        "exit_code": result.exit_code,
        "named": "process 'controller' was killed by SIGKILL" in result.failure,
        "cause": "none",
        "gap_periods": None,
        "gap_ms": None,
        "command_age_ms": None,
        "caught_up_periods": None,
        "event_step": None,
        "failure": result.failure,
    }
    bag = read_bag(result.bag_path, [topics.SAFETY, topics.COMMAND, topics.TIMING])
    if bag.get(topics.SAFETY) and bag.get(topics.COMMAND):
        event_stamp = float(bag[topics.SAFETY]["header.stamp_s"][0])
        last_command = float(bag[topics.COMMAND]["header.stamp_s"][-1])
        # the kill's trip: the newest valid command the plant had is the dead controller's last, Command(kill-1);
        # an older one means the watchdog tripped on a late controller before the kill (a loaded machine)
        newest = int(bag[topics.SAFETY]["last_command_step"][0])
        row["event_step"] = int(bag[topics.SAFETY]["step"][0])
        row["cause"] = "kill" if newest == kill_step - 1 and row["named"] else EARLY
        row["gap_ms"] = (event_stamp - last_command) * 1e3
        row["gap_periods"] = round((event_stamp - last_command) / ts_s)
        row["command_age_ms"] = float(bag[topics.SAFETY]["command_age_s"][0]) * 1e3
        timing = bag.get(topics.TIMING)  # heli-sil's plant: periods it integrated in a catch-up of a late tick,
        if timing:  # which its watchdog does not hold against the controller (they widen the gap by one each)
            steps, late = timing["step"], timing["lateness_s"]
            row["caught_up_periods"] = int(
                sum(1 for k, x in zip(steps, late, strict=True) if newest < k <= int(row["event_step"]) and x >= ts_s)
            )
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m heli_bringup.bench_watchdog", description=__doc__.split("\n\n")[0])
    ap.add_argument("--kills", type=int, default=10, help="trials (default 10)")
    ap.add_argument("--plant", choices=PLANTS, default="heli-sil", help="heli-sil's plant or the rig emulator")
    ap.add_argument("--ts", type=float, default=0.01, help="the sample period [s] (default 0.01)")
    ap.add_argument("--seed", type=int, default=25)
    ap.add_argument("--out", type=Path, default=Path("runs"), help="directory of the JSON table")
    args = ap.parse_args(argv)
    if args.kills < 1 or not args.ts > 0.0:
        print("error: --kills must be >= 1 and --ts > 0", file=sys.stderr)
        return 3
    rng = random.Random(args.seed)
    print(
        f"watchdog: {args.kills} SIGKILLs of the controller, plant {args.plant}, Ts = {args.ts * 1e3:g} ms, "
        f"bound 2·Ts = {2 * args.ts * 1e3:g} ms",
        flush=True,
    )
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.kills):
            rows.append(_trial(args.plant, args.ts, rng.randint(*KILL_STEPS), Path(tmp)))
            r = rows[-1]
            if r["gap_ms"] is None:
                print(f"  kill at step {r['kill_step']}: exit {r['exit_code']}, no safety stop: {r['failure']}")
            else:
                print(
                    f"  kill at step {r['kill_step']}: exit {r['exit_code']}, {r['cause']}: zero PWM "
                    f"{r['gap_ms']:.1f} ms after the last command recorded (stamps), {r['command_age_ms']:.1f} ms "
                    f"after the newest valid command's arrival (wall); {r['caught_up_periods']} period(s) caught up",
                    flush=True,
                )
    kills = [r for r in rows if r["cause"] == "kill"]
    gaps = [r["gap_ms"] for r in kills]
    ages = [r["command_age_ms"] for r in kills]
    ok = sum(1 for r in kills if r["exit_code"] == 5)
    early = sum(1 for r in rows if r["cause"] == EARLY)
    print(
        "\n| trials | tripped by the kill (exit 5, controller named) | tripped before the kill | "
        "last command → zero PWM, stamps p50 / max [ms] | wall p50 / max [ms] |"
    )
    print("|---|---|---|---|---|")
    if gaps:
        print(
            f"| {len(rows)} | {ok} | {early} | {statistics.median(gaps):.1f} / {max(gaps):.1f} | "
            f"{statistics.median(ages):.1f} / {max(ages):.1f} |"
        )
    else:
        print(f"| {len(rows)} | {ok} | {early} | - | - |")
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"bench-watchdog-{datetime.now().strftime('%Y%m%d-%H%M%S')}.json"
    table = {"plant": args.plant, "ts_s": args.ts, "seed": args.seed, "trials": rows}
    path.write_text(json.dumps(table, indent=2) + "\n", encoding="utf-8")
    print(f"wrote {path}")
    return 0 if ok + early == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
