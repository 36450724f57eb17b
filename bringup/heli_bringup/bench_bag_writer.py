"""Writing cost per message: the old ``rosbags`` writer against :class:`heli_bringup.bag_writer.BagWriter`.

``python -m heli_bringup.bench_bag_writer [--messages 100000] [--repeat 3]`` writes the same messages (real
heli_msgs CDR bytes on the four per-step topics of an open-loop run, wall-clock log times) into fresh bags in
one process and prints messages/s (best of ``--repeat``, open + writes + close) and the bytes per step, from
which the chunk size's loss bound follows; and the cost of the open chunk's count bound (the recorder's
``max_pending_steps``: a chunk goes to disk every N steps whatever its size). Part of ``make bench``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from heli_bringup.bag_storage import DEFAULT_CHUNK_SIZE
from heli_bringup.bag_writer import BagWriter
from heli_bringup.recorder import DEFAULT_MAX_PENDING_STEPS
from heli_common import topics
from heli_common.bags import heli_typestore

PER_STEP = (topics.MEASUREMENT, topics.PLANT_TRUTH, topics.CLOCK, topics.COMMAND)
MCAP_MESSAGE_OVERHEAD = 1 + 8 + 2 + 4 + 8 + 8  # opcode, length, channel, sequence, log and publish time


def step_messages(typestore: Any, n_steps: int) -> list[tuple[str, bytes]]:
    """CDR bytes of ``n_steps`` steps (four messages each), as the plant and commander publish them."""
    t = typestore.types
    out: list[tuple[str, bytes]] = []
    for k in range(n_steps):
        stamp = t["builtin_interfaces/msg/Time"](sec=k // 1000, nanosec=(k % 1000) * 1_000_000)
        header = t["std_msgs/msg/Header"](stamp=stamp, frame_id="")
        msgs = {
            topics.MEASUREMENT: t["heli_msgs/msg/Measurement"](header, k, 0.1, 0.2, 30.0, -20.0, 0.01, 0.02),
            topics.PLANT_TRUTH: t["heli_msgs/msg/PlantTruth"](header, k, *(0.5,) * 9),
            topics.CLOCK: t["rosgraph_msgs/msg/Clock"](stamp),
            topics.COMMAND: t["heli_msgs/msg/Command"](header, k, 30.0, -20.0, 0.0, 0.0, 30.0, -20.0, "scripted"),
        }
        out.extend((topic, bytes(typestore.serialize_cdr(msg, topics.MSG_TYPES[topic]))) for topic, msg in msgs.items())
    return out


def _write(writer: Any, typestore: Any, messages: list[tuple[str, bytes]], custom: str) -> float:
    t0 = time.perf_counter()
    writer.open()
    writer.set_custom_data("heli_sil.scenario", custom)
    conns = {topic: writer.add_connection(topic, topics.MSG_TYPES[topic], typestore=typestore) for topic in PER_STEP}
    for topic, data in messages:
        writer.write(conns[topic], time.time_ns(), data)
    writer.close()
    return time.perf_counter() - t0


def bench(
    n_messages: int, repeat: int, chunk_sizes: list[int], pending_steps: Sequence[int] = ()
) -> list[tuple[str, float, int]]:
    from rosbags.rosbag2 import StoragePlugin, Writer

    typestore = heli_typestore()
    messages = step_messages(typestore, (n_messages + len(PER_STEP) - 1) // len(PER_STEP))[:n_messages]
    results = []
    root = Path(tempfile.mkdtemp(prefix="bench_bag_writer_"))
    try:
        makers: list[tuple[str, Any]] = [
            (
                "rosbags Writer (1 MiB chunks, all in memory until close)",
                lambda p: Writer(p, version=9, storage_plugin=StoragePlugin.MCAP),
            )
        ]
        for size in chunk_sizes:
            makers.append(
                (
                    f"BagWriter, {size // 1024} KiB chunks{' (default)' if size == DEFAULT_CHUNK_SIZE else ''}",
                    lambda p, size=size: BagWriter(p, chunk_size=size),
                )
            )
        for steps in pending_steps:
            default = " (the recorder's default)" if steps == DEFAULT_MAX_PENDING_STEPS else ""
            makers.append(
                (
                    f"BagWriter, {DEFAULT_CHUNK_SIZE // 1024} KiB chunks, at most {steps} steps open{default}",
                    lambda p, steps=steps: BagWriter(p, max_pending_messages=steps * len(PER_STEP)),
                )
            )
        for i, (label, make) in enumerate(makers):
            best = float("inf")
            for r in range(repeat):
                bag = root / f"bag{i}_{r}"
                best = min(best, _write(make(bag), typestore, messages, "name: bench\n"))
                size = (bag / f"{bag.name}.mcap").stat().st_size
            results.append((label, len(messages) / best, size))
    finally:
        shutil.rmtree(root, ignore_errors=True)
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m heli_bringup.bench_bag_writer", description=__doc__)
    parser.add_argument("--messages", type=int, default=100_000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--chunk-kib", type=int, nargs="*", default=[32, 64, 1024])
    parser.add_argument("--pending-steps", type=int, nargs="*", default=[DEFAULT_MAX_PENDING_STEPS, 10])
    args = parser.parse_args(argv)
    typestore = heli_typestore()
    step = step_messages(typestore, 1)
    step_bytes = sum(len(d) + MCAP_MESSAGE_OVERHEAD for _, d in step)
    print(
        f"{args.messages} messages, 4 topics; one step = "
        + ", ".join(f"{t} {len(d)} B" for t, d in step)
        + f" = {step_bytes} B in a chunk (CDR + {MCAP_MESSAGE_OVERHEAD} B MCAP record each)"
    )
    steps = DEFAULT_CHUNK_SIZE / step_bytes
    print(
        f"default chunk {DEFAULT_CHUNK_SIZE // 1024} KiB = {steps:.0f} steps of these four topics "
        f"= {steps * 1e-3:.3f} s simulated at Ts = 1 ms, {steps * 1e-2:.2f} s at Ts = 10 ms"
    )
    results = bench(args.messages, args.repeat, [k * 1024 for k in args.chunk_kib], args.pending_steps)
    for label, rate, size in results:
        print(f"  {label:<60s} {rate:>10,.0f} messages/s   ({size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
