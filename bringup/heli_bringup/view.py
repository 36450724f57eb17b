"""``heli-sil view BAG``: serve a recorded bag through the live viewer's Foxglove WebSocket server, for Foxglove or
PlotJuggler, without any conversion (no ROS needed).

    heli-sil view runs/<run>/bag [--port 8765] [--speed 1.0]

The bag's own channels and ``ros2msg`` definitions are served, the CDR bytes unchanged, each message at the
simulated time of its stamp (``/parameter_events``, stamped with the wall clock, at the simulated time of
the last measurement recorded before it), the way the live viewer serves a run. Playback starts when the
first client subscribes, paced by the wall clock × ``--speed``; the server advertises the bag's time range,
so Foxglove shows its playback bar (play, pause, seek, speed). At the end it waits for Ctrl-C (or exits,
with ``--exit-at-end``).
"""

from __future__ import annotations

import argparse
import bisect
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from heli_bringup.view_server import cdr_channel, stamp_ns, start_view_server, write_endpoint
from heli_common import topics
from heli_common.view_config import DEFAULT_VIEW_PORT, LOCAL_HOST

PACE_SLICE_S = 0.01
EXIT_BAD_BAG = 3


@dataclass(frozen=True)
class BagMessage:
    t_ns: int  # simulated time
    topic: str
    raw: bytes


def load_bag(bag_dir: Path) -> tuple[dict[str, tuple[str, str]], list[BagMessage]]:
    """({topic: (msgtype, ros2msg definition)}, messages in simulated-time order) of a rosbag2 MCAP bag."""
    from mcap.reader import make_reader

    files = sorted(bag_dir.glob("*.mcap"))
    if not files:
        raise FileNotFoundError(f"{bag_dir}: no .mcap file (a heli-sil bag directory holds one)")
    channels: dict[str, tuple[str, str]] = {}
    step_msgs: list[BagMessage] = []
    events: list[tuple[int, str, bytes]] = []
    clock_marks: list[tuple[int, int]] = []  # (log time, simulated time) of each measurement
    for path in files:
        with open(path, "rb") as f:
            for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
                if schema is None:
                    continue
                channels.setdefault(channel.topic, (schema.name, schema.data.decode("utf-8")))
                if channel.topic in (topics.PARAMETER_EVENTS, topics.ESTOP):  # no stamp: placed by log time
                    events.append((message.log_time, channel.topic, message.data))
                    continue
                t_ns = stamp_ns(message.data)
                step_msgs.append(BagMessage(t_ns, channel.topic, message.data))
                if channel.topic == topics.MEASUREMENT:
                    clock_marks.append((message.log_time, t_ns))
    marks = sorted(clock_marks)
    logs = [m[0] for m in marks]
    for log_time, topic, raw in events:
        i = bisect.bisect_right(logs, log_time) - 1
        step_msgs.append(BagMessage(marks[i][1] if i >= 0 else 0, topic, raw))
    step_msgs.sort(key=lambda m: m.t_ns)
    return channels, step_msgs


class Player:
    """Paced playback with Foxglove's controls: play, pause, seek, speed."""

    def __init__(self, messages: list[BagMessage], channels: dict[str, Any], speed: float):
        self.messages = messages
        self.times = [m.t_ns for m in messages]
        self.channels = channels
        self.speed = speed
        self.index = 0
        self.now_ns = self.times[0] if self.times else 0
        self.playing = False
        self.lock = threading.Lock()
        self.stopped = threading.Event()
        self.ended = threading.Event()
        self.server: Any = None

    def state(self, request_id: str | None = None, did_seek: bool = False) -> Any:
        from foxglove.websocket import PlaybackState, PlaybackStatus

        status = (
            PlaybackStatus.Ended
            if self.index >= len(self.messages)
            else (PlaybackStatus.Playing if self.playing else PlaybackStatus.Paused)
        )
        return PlaybackState(status, self.now_ns, self.speed, did_seek, request_id)

    def control(self, request: Any) -> Any:
        from foxglove.websocket import PlaybackCommand

        with self.lock:
            did_seek = request.seek_time is not None
            if did_seek:
                self.now_ns = int(request.seek_time)
                self.index = bisect.bisect_left(self.times, self.now_ns)
                self.ended.clear()
            if request.playback_speed > 0:
                self.speed = float(request.playback_speed)
            self.playing = request.playback_command == PlaybackCommand.Play
            return self.state(request.request_id, did_seek)

    def play(self) -> None:
        with self.lock:
            self.playing = True

    def run(self) -> None:
        last = time.monotonic()
        while not self.stopped.is_set():
            self.stopped.wait(PACE_SLICE_S)
            now = time.monotonic()
            with self.lock:
                if self.playing and self.index < len(self.messages):
                    self.now_ns += int((now - last) * self.speed * 1e9)
                    end = bisect.bisect_right(self.times, self.now_ns)
                    for m in self.messages[self.index : end]:
                        self.channels[m.topic].log(m.raw, log_time=m.t_ns)
                    self.index = max(self.index, end)
                    if self.server is not None:
                        self.server.broadcast_time(self.now_ns)
                        if self.index >= len(self.messages):
                            self.server.broadcast_playback_state(self.state())
                    if self.index >= len(self.messages):
                        self.ended.set()
            last = now


def _listener(player: Player) -> Any:
    from foxglove.websocket import ServerListener

    class Listener(ServerListener):
        def on_subscribe(self, client: Any, channel: Any) -> None:
            player.play()

        def on_playback_control_request(self, playback_control_request: Any) -> Any:
            return player.control(playback_control_request)

    return Listener()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="heli-sil view", description=__doc__.split("\n\n")[0])
    ap.add_argument("bag", type=Path, help="a heli-sil bag directory (rosbag2, MCAP)")
    ap.add_argument("--port", type=int, default=DEFAULT_VIEW_PORT, help="TCP port (0: a free one)")
    ap.add_argument("--host", default=LOCAL_HOST, help="interface to listen on (default 127.0.0.1)")
    ap.add_argument("--speed", type=float, default=1.0, help="playback speed, × real time of the simulation")
    ap.add_argument("--endpoint-file", type=Path, help="write the bound host/port/url there (JSON)")
    ap.add_argument("--exit-at-end", action="store_true", help="exit once playback reached the end")
    args = ap.parse_args(argv)
    if not args.speed > 0:
        print("error: --speed must be > 0", file=sys.stderr)
        return EXIT_BAD_BAG
    try:
        definitions, messages = load_bag(args.bag)
    except (OSError, ValueError) as exc:
        print(f"error: {args.bag}: {exc}", file=sys.stderr)
        return EXIT_BAD_BAG
    if not messages:
        print(f"error: {args.bag}: no messages", file=sys.stderr)
        return EXIT_BAD_BAG
    from foxglove.websocket import Capability

    channels = {topic: cdr_channel(topic, msgtype, text) for topic, (msgtype, text) in definitions.items()}
    player = Player(messages, channels, args.speed)
    try:
        server = start_view_server(
            "heli-sil view",
            args.host,
            args.port,
            1024,
            listener=_listener(player),
            capabilities=[Capability.Time],
            playback_time_range=(messages[0].t_ns, messages[-1].t_ns),
        )
    except RuntimeError as exc:  # foxglove's FoxgloveError, e.g. the port is taken
        print(f"error: cannot listen on {args.host}:{args.port}: {exc} (--port 0 picks a free one)", file=sys.stderr)
        return EXIT_BAD_BAG
    player.server = server
    if args.endpoint_file is not None:
        write_endpoint(args.endpoint_file, args.host, server.port)
    print(
        f"serving {args.bag} ({len(messages)} messages, {len(channels)} topics, "
        f"{(messages[-1].t_ns - messages[0].t_ns) / 1e9:.2f} s) on ws://{args.host}:{server.port} "
        "(Foxglove: Open connection → Foxglove WebSocket); playback starts when a client subscribes; Ctrl-C ends",
        flush=True,
    )
    previous = signal.signal(signal.SIGINT, lambda _s, _f: player.stopped.set())
    thread = threading.Thread(target=player.run, daemon=True)
    thread.start()
    try:
        while not player.stopped.is_set():
            if args.exit_at_end and player.ended.wait(0.1):
                player.stopped.wait(0.2)  # the last frames leave the server's queue
                break
            player.stopped.wait(0.1)
    finally:
        player.stopped.set()
        thread.join(2.0)
        server.stop()
        signal.signal(signal.SIGINT, previous)
    return 0


if __name__ == "__main__":
    sys.exit(main())
