"""Real-time timing (heli_common.step_timing): the lateness statistics with p99.9, the attribution of each miss on
synthetic timing series (no ROS), and the same through a bag — the run summary's lines and the report's
real-time section with its histogram; a bag recorded before the attribution fields existed still reads."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from heli_analysis.lateness import FIGURE_FILE, load_timing, realtime_section
from heli_bringup.supervisor import realtime_notes
from heli_common import topics
from heli_common.bags import heli_typestore, read_bag
from heli_common.step_timing import (
    CAUSE_GC,
    CAUSE_LATE_COMMAND,
    CAUSE_PLANT_LATE,
    CAUSE_PUBLISH,
    CAUSE_STARTUP,
    CAUSES,
    NodeTiming,
    PlantTiming,
    attribute_misses,
    histogram,
    lateness_stats,
    loop_parts,
    misses_by_cause,
    summarise,
)

TS = 0.01
N = 400
# The steps that miss, and what made each (the series below are built so).
STARTUP_K, PLANT_GC_K, NODE_GC_K, PUBLISH_K, PLANT_LATE_K, SLOW_K = 20, 150, 200, 250, 300, 350
OLD_STEP_TIMING = """std_msgs/Header header
uint64 step
float64 lateness_s
uint64 command_step
bool deadline_missed
"""


def series() -> tuple[dict[str, np.ndarray], dict[str, dict[str, np.ndarray]]]:
    """Columns as a bag holds them: the plant's /heli/timing and the two loop nodes' timing, one row per step."""
    k = np.arange(N)
    due = 100.0 + (k + 1) * TS
    late = np.full(N, 1e-4)
    late[PLANT_LATE_K - 1] = 0.008  # the tick before is late: sample PLANT_LATE_K goes out 8 ms late
    tick = due + late
    published = np.concatenate([[100.0], tick[:-1] + 2e-4])  # sample k goes out at the tick that advanced k-1
    publish = np.full(N, 1e-4)
    publish[PUBLISH_K] = 0.003
    plant_gc = np.zeros(N)
    plant_gc[PLANT_GC_K - 1] = 0.004
    missed = np.zeros(N, bool)
    missed[[STARTUP_K, PLANT_GC_K, NODE_GC_K, PUBLISH_K, PLANT_LATE_K, SLOW_K]] = True
    plant = {
        "step": k,
        "lateness_s": late,
        "deadline_missed": missed,
        "command_step": np.where(missed, k - 1, k),
        "tick_s": tick,
        "sample_published_s": published,
        "publish_s": publish,
        "gc_s": plant_gc,
        "gc_collections": (plant_gc > 0).astype(int),
    }
    est_compute = np.full(N, 1e-4)
    est_compute[SLOW_K] = 0.012
    est_gc = np.zeros(N)
    est_gc[NODE_GC_K] = 0.002
    est_received = published + 2e-4
    est_published = est_received + est_compute + 1e-4
    ctl_received = est_published + 2e-4
    ctl_published = ctl_received + 2e-4
    nodes = {
        "estimator": {
            "step": k,
            "received_s": est_received,
            "published_s": est_published,
            "compute_s": est_compute,
            "publish_s": np.full(N, 1e-4),
            "gc_s": est_gc,
            "gc_collections": (est_gc > 0).astype(int),
        },
        "controller": {
            "step": k,
            "received_s": ctl_received,
            "published_s": ctl_published,
            "compute_s": np.full(N, 1e-4),
            "publish_s": np.full(N, 1e-4),
            "gc_s": np.zeros(N),
            "gc_collections": np.zeros(N, int),
        },
    }
    return plant, nodes


def test_lateness_statistics_give_p50_p99_p999_and_max():
    late = np.arange(1, 10001) * 1e-6  # 1 µs .. 10 ms
    s = lateness_stats(PlantTiming(np.arange(late.size), late, np.zeros(late.size, bool)), TS)
    assert s.steps == 10000 and s.max_s == pytest.approx(0.01)
    assert s.p50_s == pytest.approx(np.percentile(late, 50)) and s.p999_s == pytest.approx(np.percentile(late, 99.9))
    assert s.p99_s < s.p999_s < s.max_s and s.later_than_half == 5000
    assert "p99.9 9.990 ms" in s.describe()


def test_each_miss_gets_the_cause_that_made_it():
    plant_cols, node_cols = series()
    plant = PlantTiming.from_columns(plant_cols)
    nodes = [NodeTiming.from_columns(name, cols) for name, cols in node_cols.items()]
    misses = {m.step: m for m in attribute_misses(plant, TS, nodes)}
    assert {k: m.cause for k, m in misses.items()} == {
        STARTUP_K: CAUSE_STARTUP,
        PLANT_GC_K: CAUSE_GC,
        NODE_GC_K: CAUSE_GC,
        PUBLISH_K: CAUSE_PUBLISH,
        PLANT_LATE_K: CAUSE_PLANT_LATE,
        SLOW_K: CAUSE_LATE_COMMAND,
    }
    assert misses[PLANT_GC_K].detail == "4.00 ms in the plant's process"
    assert misses[NODE_GC_K].detail == "2.00 ms in estimator's process"
    assert misses[PUBLISH_K].detail == f"the plant's sample {PUBLISH_K}: 3.00 ms"
    assert misses[PLANT_LATE_K].detail.startswith("the loop had ")
    assert misses[SLOW_K].detail.startswith("estimator computed 12.00 ms")
    assert misses[SLOW_K].t_s == pytest.approx(SLOW_K * TS)
    lost = {k: v.copy() for k, v in plant_cols.items()}
    lost["tick_s"][PUBLISH_K] += 0.006  # the command out 5+ ms before the tick, and not in: its delivery
    lost["publish_s"][PUBLISH_K] = 1e-4
    detail = next(m.detail for m in attribute_misses(PlantTiming.from_columns(lost), TS, nodes) if m.step == PUBLISH_K)
    assert detail.startswith("the plant's delivery of the command took over ") and "went out" not in detail, detail
    counts = misses_by_cause(list(misses.values()))
    assert list(counts) == list(CAUSES) and sum(counts.values()) == 6


def test_without_the_new_fields_the_lateness_alone_attributes():
    """A bag from before the attribution fields: start-up, a late plant tick (from the lateness of the tick
    before) and late commands are still told apart; gc and publish need the fields."""
    plant_cols, _ = series()
    old = {k: plant_cols[k] for k in ("step", "lateness_s", "deadline_missed", "command_step")}
    causes = {m.step: m.cause for m in attribute_misses(PlantTiming.from_columns(old), TS)}
    assert causes[STARTUP_K] == CAUSE_STARTUP and causes[PLANT_LATE_K] == CAUSE_PLANT_LATE
    assert {causes[k] for k in (PLANT_GC_K, NODE_GC_K, PUBLISH_K, SLOW_K)} == {CAUSE_LATE_COMMAND}


def test_the_loop_parts_say_where_each_step_s_time_went():
    plant_cols, node_cols = series()
    plant = PlantTiming.from_columns(plant_cols)
    nodes = [NodeTiming.from_columns(name, cols) for name, cols in node_cols.items()]
    parts = loop_parts(plant, nodes[::-1])  # in the loop's order whatever the order given
    assert list(parts) == [
        "plant publish",
        "estimator delivery",
        "estimator compute",
        "estimator publish",
        "controller delivery",
        "controller compute",
        "controller publish",
        "slack to the tick",
    ]
    assert np.allclose(parts["estimator delivery"], 2e-4) and np.allclose(parts["controller delivery"], 2e-4)
    assert parts["estimator compute"][SLOW_K] == pytest.approx(0.012)
    assert parts["slack to the tick"][SLOW_K] < 0 < parts["slack to the tick"][SLOW_K - 1]  # the slow step's came late
    without = loop_parts(
        PlantTiming.from_columns({k: plant_cols[k] for k in ("step", "lateness_s", "deadline_missed")}), nodes[:1]
    )
    assert list(without) == ["estimator compute", "estimator publish"]
    missing = NodeTiming.from_columns("controller", {k: v[:10] for k, v in node_cols["controller"].items()})
    assert np.isnan(loop_parts(plant, [missing])["controller compute"][10:]).all()


def test_the_histogram_counts_every_step():
    plant_cols, _ = series()
    edges, counts = histogram(plant_cols["lateness_s"], TS)
    assert counts.sum() == N and edges[0] <= 1e-4 and edges[-1] >= TS and np.all(np.diff(edges) > 0)


def _write_bag(path, plant_cols, node_cols, store=None):
    store = store or heli_typestore()
    ty = store.types
    fields = {f for f, _ in store.fielddefs["heli_msgs/msg/StepTiming"][1]}

    def header(t):
        sec = int(math.floor(t))
        stamp = ty["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((t - sec) * 1e9)))
        return ty["std_msgs/msg/Header"](stamp=stamp, frame_id="")

    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        plant = writer.add_connection(topics.TIMING, topics.MSG_TYPES[topics.TIMING], typestore=store)
        conns = {
            name: writer.add_connection(topics.NODE_TIMING_TOPICS[name], "heli_msgs/msg/NodeTiming", typestore=store)
            for name in node_cols
        }
        for i in range(N):
            stamp = (i + 1) * 10_000_000
            row = {f: plant_cols[f][i] for f in fields - {"header"}}
            msg = ty["heli_msgs/msg/StepTiming"](
                header=header(i * TS),
                **{
                    f: (bool(v) if f == "deadline_missed" else v.item() if hasattr(v, "item") else v)
                    for f, v in row.items()
                },
            )
            writer.write(plant, stamp, store.serialize_cdr(msg, "heli_msgs/msg/StepTiming"))
            for name, cols in node_cols.items():
                node = ty["heli_msgs/msg/NodeTiming"](header=header(i * TS), **{f: cols[f][i].item() for f in cols})
                writer.write(conns[name], stamp, store.serialize_cdr(node, "heli_msgs/msg/NodeTiming"))
    (path / "scenario.yaml").write_text(f"name: rt\nmode: realtime\nts_s: {TS}\n", encoding="utf-8")
    return path


def test_the_run_summary_gives_p999_and_the_misses_by_cause(tmp_path):
    plant_cols, node_cols = series()
    lines = realtime_notes(_write_bag(tmp_path / "bag", plant_cols, node_cols), TS)
    first, causes, loop = lines[:3]
    assert "p99.9" in first and f"6 deadline misses of {N} steps" in first, lines
    assert causes.startswith("real time: misses by cause: start-up 1, garbage collection 2, publish blocked 1"), causes
    assert "plant tick late 1, late command 1" in causes and f"at t = {STARTUP_K * TS:.2f} s" in causes
    assert loop.startswith("real time: loop per step (p50 / p99): estimator compute"), loop


def test_the_report_section_has_the_histogram_and_the_misses_by_cause(tmp_path):
    plant_cols, node_cols = series()
    bag = _write_bag(tmp_path / "bag", plant_cols, node_cols)
    out = tmp_path / "report"
    out.mkdir()
    lines, figures = realtime_section({"rt": bag}, out)
    text = "\n".join(lines)
    assert "## Real time: step lateness and deadline misses" in text
    assert "| rt | 10 | 400 |" in text and "6 (1.50 %)" in text, text
    for cause in CAUSES:
        assert f"| rt | {cause} | " in text, (cause, text)
    assert figures == [out / FIGURE_FILE] and figures[0].stat().st_size > 10_000
    assert f"![realtime_lateness]({FIGURE_FILE})" in text


def test_a_bag_recorded_before_the_attribution_fields_reads(tmp_path):
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(OLD_STEP_TIMING, "heli_msgs/msg/StepTiming"))
    plant_cols, _ = series()
    bag = _write_bag(tmp_path / "old", plant_cols, {}, store)
    assert "tick_s" not in read_bag(bag, [topics.TIMING])[topics.TIMING]  # the old definition, from the bag
    summary = load_timing(bag)
    assert summary is not None and summary.stats.misses == 6 and summary.nodes == []
    assert summarise({k: plant_cols[k] for k in ("step", "lateness_s", "deadline_missed")}, TS).stats.steps == N
