"""``heli-sil bag info DIR``: what ``ros2 bag info`` prints for a rosbag2 directory, from its metadata (a
stand-in for rosbag2's command, which the package registries do not carry). A bag with ``/heli/measurement``
but no ``/heli/plant_truth`` (a rig's) gets one more line saying what the analysis measures its estimators
against (docs/decisions.md#bags-without-truth)."""

from __future__ import annotations

import argparse
import sys
from datetime import UTC, datetime
from pathlib import Path

from heli_common import topics
from heli_common.command_line import parse_args, prog
from heli_common.timing import NS_PER_S


def truth_line(topic_names: set[str]) -> str | None:
    """The line of a bag with a measurement and no plant truth (None otherwise)."""
    if topics.PLANT_TRUTH in topic_names or topics.MEASUREMENT not in topic_names:
        return None
    from heli_sim.velocity_reference import reference_label

    return (
        f"Plant truth:       none ({topics.PLANT_TRUTH} not recorded): heli-sil report, Run.metrics() and the "
        f"sweeps measure the estimators against the {reference_label()} of {topics.MEASUREMENT}"
    )


def info_text(bag_dir: Path) -> str:
    import yaml
    from rosbags.rosbag2 import Reader

    info = yaml.safe_load((bag_dir / "metadata.yaml").read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
    with Reader(bag_dir) as reader:
        files = sorted(p.name for p in bag_dir.glob("*.mcap")) or sorted(p.name for p in bag_dir.glob("*.db3"))
        size = sum((bag_dir / f).stat().st_size for f in files)
        start, end = reader.start_time, reader.end_time
        duration_s = max(0, end - start) / NS_PER_S if reader.message_count else 0.0

        def stamp(ns: int) -> str:
            return datetime.fromtimestamp(ns / NS_PER_S, tz=UTC).strftime("%b %d %Y %H:%M:%S.%f")[:-3]

        lines = [
            f"Files:             {', '.join(files)}",
            f"Bag size:          {size / 1024:.1f} KiB",
            f"Storage id:        {info.get('storage_identifier', 'unknown')}",
            f"ROS Distro:        {reader.ros_distro or info.get('ros_distro') or 'unknown'}",
            f"Duration:          {duration_s:.9f}s",
            f"Start:             {stamp(start) if reader.message_count else '-'} ({start / NS_PER_S:.9f})",
            f"End:               {stamp(end) if reader.message_count else '-'} ({end / NS_PER_S:.9f})",
            f"Messages:          {reader.message_count}",
        ]
        conns = sorted(reader.connections, key=lambda c: c.topic)
        for i, c in enumerate(conns):
            head = "Topic information: " if i == 0 else " " * 19
            lines.append(
                f"{head}Topic: {c.topic} | Type: {c.msgtype} | Count: {c.msgcount} | Serialization Format: cdr"
            )
        truth = truth_line({c.topic for c in conns})
        if truth is not None:
            lines.append(truth)
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from rosbags.rosbag2 import ReaderError

    ap = argparse.ArgumentParser(prog=prog("python -m heli_bringup.bag_info"), description=__doc__.split("\n\n")[0])
    ap.add_argument("bag", type=Path, help="rosbag2 directory")
    args = parse_args(ap, argv)
    try:
        print(info_text(args.bag))
    except (ReaderError, OSError, KeyError, TypeError, ValueError) as exc:
        print(
            f"error: {args.bag}: not a readable bag ({exc}); if its recorder died, try "
            f"'heli-sil bag recover {args.bag}'",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
