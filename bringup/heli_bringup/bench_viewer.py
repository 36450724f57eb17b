"""``make bench`` (part): what the live viewer costs the lockstep loop — the graph's µs per step with the viewer
on and a Foxglove client connected and reading every topic, against the viewer off, in both layouts.

    python -m heli_bringup.bench_viewer [--steps 3000] [--repeats 3]

Runs alternate (off, on, off, on, ...) so that the machine's drift falls on both alike; each figure is the
median over the repeats of the plant's own stepping time (first sample to last, as :mod:`heli_bringup.bench`
times the graph). The client is the standard library + ``websockets`` (subprotocol ``foxglove.sdk.v1``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from heli_bringup.bench import CNN_SCENARIO, plant_stepping_s

SUBPROTOCOL = "foxglove.sdk.v1"
ENDPOINT_WAIT_S = 120.0


class ReadingClient(threading.Thread):
    """Connects as soon as the viewer has written its endpoint, subscribes to every advertised channel and
    reads until the server goes away; counts the message frames."""

    def __init__(self, endpoint: Path):
        super().__init__(daemon=True)
        self.endpoint = endpoint
        self.frames = 0
        self.stop = threading.Event()

    def run(self) -> None:
        from websockets.exceptions import ConnectionClosed
        from websockets.sync.client import connect
        from websockets.typing import Subprotocol

        deadline = time.monotonic() + ENDPOINT_WAIT_S
        while not self.endpoint.exists() and time.monotonic() < deadline and not self.stop.is_set():
            self.stop.wait(0.05)
        if not self.endpoint.exists():
            return
        url = json.loads(self.endpoint.read_text(encoding="utf-8"))["url"]
        with connect(url, subprotocols=[Subprotocol(SUBPROTOCOL)], max_size=None) as ws:
            subscribed: set[int] = set()
            while not self.stop.is_set():
                try:
                    frame = ws.recv(timeout=0.5)
                except TimeoutError:
                    continue
                except ConnectionClosed:
                    return
                if isinstance(frame, bytes):
                    self.frames += 1
                    continue
                msg = json.loads(frame)
                if msg.get("op") == "advertise":
                    new = [c["id"] for c in msg["channels"] if c["id"] not in subscribed]
                    subscribed.update(new)
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": i, "channelId": i} for i in new]}))


def one_run(layout: str, view: bool, steps: int, tmp: Path, label: str) -> tuple[float, int]:
    """(µs per step of the lockstep loop, message frames the client received)."""
    from heli_bringup.graph import VIEWER_ENDPOINT_FILE
    from heli_bringup.supervisor import run_scenario
    from heli_sim.scenario import load_scenario
    from heli_sim.shipped import shipped_scenario

    overrides: dict[str, Any] = {"duration_s": steps * 0.01, "layout": layout}
    if view:
        overrides |= {"view.enabled": True, "view.port": 0}
    s = load_scenario(shipped_scenario(CNN_SCENARIO), overrides)
    run_dir = tmp / label
    client = ReadingClient(run_dir / "logs" / VIEWER_ENDPOINT_FILE) if view else None
    if client is not None:
        client.start()
    result = run_scenario(s, run_dir, echo=False)
    if client is not None:
        client.stop.set()
        client.join(5.0)
    if result.exit_code != 0:
        raise RuntimeError(result.summary())
    stepping = plant_stepping_s(run_dir)
    if stepping is None:
        raise RuntimeError(f"no plant stepping time in the logs of {run_dir}")
    return stepping[1] / stepping[0] * 1e6, client.frames if client is not None else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="bench_viewer", description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=3000, help="steps of each run (Ts = 10 ms, lockstep, CNN)")
    ap.add_argument("--repeats", type=int, default=3, help="runs per (layout, viewer) cell, alternating")
    args = ap.parse_args(argv)
    print(f"bench_viewer: {args.steps} steps per run, {args.repeats} alternating repeats", flush=True)
    rows: list[tuple[str, float, float, float]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for layout in ("separate", "composed"):
            off: list[float] = []
            on: list[float] = []
            frames: list[float] = []
            for i in range(args.repeats):
                off.append(one_run(layout, False, args.steps, Path(tmp), f"{layout}-off-{i}")[0])
                us_on, n_frames = one_run(layout, True, args.steps, Path(tmp), f"{layout}-on-{i}")
                on.append(us_on)
                frames.append(float(n_frames))
            rows.append((layout, statistics.median(off), statistics.median(on), statistics.median(frames)))
    print()
    print("| layout | viewer off, µs per step | viewer on + client reading, µs per step | ratio | frames to client |")
    print("|---|---|---|---|---|")
    for name, off_us, on_us, n in rows:
        print(f"| {name} | {off_us:.1f} | {on_us:.1f} | {on_us / off_us:.2f} | {n:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
