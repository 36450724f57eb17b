"""Bad input gets one line, never a traceback: a few hundred mutated scenario files through the real command
line (`heli_bringup.run.main`), each must exit 3 with one line naming the problem, and start nothing. The
mutations work on the parsed document (values, keys, nesting, YAML tags) and on the file's bytes (invalid
UTF-8, other encodings, control bytes, bit flips)."""

from __future__ import annotations

import copy
import math
import random
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml

from heli_bringup import run as run_cli

SCENARIO_DIR = Path(__file__).resolve().parents[1] / "bringup" / "scenarios"
SEED = 20261214
N_MUTANTS = 300
N_BYTE_MUTANTS = 120
# Byte sequences that are not UTF-8: a lone continuation / invalid lead byte, a truncated 2-, 3- and 4-byte
# sequence, an overlong '/', a UTF-16 surrogate, a code point above U+10FFFF, a UTF-16 byte-order mark.
INVALID_UTF8 = [
    b"\x80",
    b"\xff",
    b"\xc3\x28",
    b"\xe2\x82",
    b"\xf0\x9f\x98",
    b"\xc0\xaf",
    b"\xed\xa0\x80",
    b"\xf4\x90\x80\x80",
    b"\xff\xfe",
]
WEIRD_VALUES: list[Any] = [
    None,
    True,
    "text",
    "",
    [],
    [1, 2],
    {},
    {"a": {"b": {"c": 1}}},
    -1,
    0,
    2**70,
    -(2**70),
    1e308,
    -1e308,
    float("nan"),
    float("inf"),
    -float("inf"),
    "1e-3",
    "0x10",
    3.5,
    -0.0,
    "inf",
    [[[[[[1]]]]]],
]


def _paths(data: Any, prefix: tuple = ()) -> list[tuple]:
    """Every key path of a nested mapping/list document."""
    out = [prefix]
    if isinstance(data, dict):
        for k, v in data.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            out += _paths(v, prefix + (i,))
    return out


def _get(data: Any, path: tuple) -> Any:
    for p in path:
        data = data[p]
    return data


def _set(data: Any, path: tuple, value: Any) -> None:
    _get(data, path[:-1])[path[-1]] = value


def mutate(base: dict, rng: random.Random) -> dict | str:
    """One mutant: a value swapped for a weird one, a key renamed, a value out of range, deep nesting, a
    non-string key, or raw YAML with tags / syntax errors."""
    kind = rng.randrange(7)
    doc = copy.deepcopy(base)
    paths = [p for p in _paths(doc) if p]
    path = rng.choice(paths)
    if kind == 0:
        _set(doc, path, rng.choice(WEIRD_VALUES))
    elif kind == 1 and isinstance(path[-1], str):
        parent = _get(doc, path[:-1])
        parent[path[-1] + rng.choice(["_x", "s", "X"])] = parent.pop(path[-1])
    elif kind == 2:
        value = _get(doc, path)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            _set(doc, path, value * rng.choice([-1e9, 1e9, -1, 1e-12]) - rng.random())
        else:
            _set(doc, path, rng.choice(WEIRD_VALUES))
    elif kind == 3:
        nested: Any = 1
        for _ in range(rng.randrange(5, 60)):
            nested = {"x": nested}
        _set(doc, path, nested)
    elif kind == 4:
        parent = _get(doc, path[:-1])
        if isinstance(parent, dict):
            parent[rng.choice([1, 2.5, None, True])] = "value"
        else:
            _set(doc, path, {1: 2})
    elif kind == 5:
        return rng.choice(
            [
                "name: t\nplant: !!python/object:os.system {}\n",
                "name: [unclosed\n",
                "!!binary x\n",
                "name: t\nts_s: !!float abc\n",
                "- a\n- b\n",
                "42\n",
                "name: t\n  bad indent: 1\n",
                "\t\x00\n",
                "name: t\nduration_s: 1e400\n",
                "name: &a [*a]\n",
            ]
        )
    else:
        doc["estimator"] = rng.choice(
            [
                {"name": "cnn", "options": {"backend": rng.choice(WEIRD_VALUES)}},
                {"name": "kalman", "options": {"nope": 1}},
                {"external": "yes"},
                {"name": "truth", "options": [1]},
                "Bad Name",
                17,
            ]
        )
    return doc


def _dump(doc: dict | str) -> str:
    if isinstance(doc, str):
        return doc
    return yaml.safe_dump(doc, sort_keys=False, allow_unicode=True)


def mutants() -> list[tuple[str, str]]:
    rng = random.Random(SEED)
    bases = [yaml.safe_load(p.read_text()) for p in sorted(SCENARIO_DIR.glob("*.yaml"))]
    out = []
    for i in range(N_MUTANTS):
        text = _dump(mutate(rng.choice(bases), rng))
        out.append((f"m{i:03d}", text))
    return out


def mutate_bytes(base: bytes, rng: random.Random) -> bytes:
    """One mutant of a file's bytes: an invalid UTF-8 sequence inserted or replacing a byte, the whole file in
    another encoding (UTF-16, Latin-1 with a non-ASCII character), control bytes, a flipped bit, a multi-byte
    character cut in half at the end."""
    kind = rng.randrange(6)
    at = rng.randrange(len(base))
    if kind == 0:
        return base[:at] + rng.choice(INVALID_UTF8) + base[at:]
    if kind == 1:
        return base[:at] + bytes([rng.randrange(0x80, 0x100)]) + base[at + 1 :]
    if kind == 2:
        text = base.decode("utf-8").replace("name: ", "name: café_", 1)
        return text.encode(rng.choice(["utf-16", "utf-16-be", "latin-1", "cp1252"]))
    if kind == 3:
        return base[:at] + bytes([rng.choice([0x00, 0x01, 0x07, 0x1B, 0x7F])]) + base[at:]
    if kind == 4:
        return base[:at] + bytes([base[at] ^ (1 << rng.randrange(8))]) + base[at + 1 :]
    return base.rstrip(b"\n") + " # é".encode()[:-1]


def byte_mutants() -> list[tuple[str, bytes]]:
    rng = random.Random(SEED + 1)
    bases = [p.read_bytes() for p in sorted(SCENARIO_DIR.glob("*.yaml"))]
    return [(f"b{i:03d}", mutate_bytes(rng.choice(bases), rng)) for i in range(N_BYTE_MUTANTS)]


def _is_valid(path: Path) -> bool:
    from heli_sim.scenario import ScenarioError, load_scenario

    try:
        load_scenario(path)
    except ScenarioError:
        return False
    return True


def _misbehaviours(files: list[tuple[str, bytes]], tmp_path: Path, capsys) -> tuple[list[str], int]:
    """Each invalid file through the command line: anything but exit 3 with one line is a misbehaviour."""
    failures, accepted = [], 0
    for name, data in files:
        path = tmp_path / f"{name}.yaml"
        path.write_bytes(data)
        if _is_valid(path):  # some mutations leave a valid scenario (e.g. a weird but legal description)
            accepted += 1
            continue
        try:
            code = run_cli.main([str(path), "--out", str(tmp_path / "out" / name)])
        except BaseException as exc:  # the point of the test: nothing may escape
            failures.append(f"{name}: raised {type(exc).__name__}: {exc}\n{data!r}")
            continue
        err = capsys.readouterr().err.strip().splitlines()
        if code != 3 or len(err) != 1 or "Traceback" in "".join(err) or not err[0].startswith("error: scenario"):
            failures.append(f"{name}: exit {code}, stderr {err!r}\n{data!r}")
    return failures, accepted


def test_mutated_scenarios_fail_with_one_line_and_start_nothing(tmp_path, monkeypatch, capsys):
    started: list[Any] = []
    monkeypatch.setattr(run_cli, "run_scenario", lambda *a, **k: started.append(a))
    failures, accepted = _misbehaviours([(n, t.encode()) for n, t in mutants()], tmp_path, capsys)
    assert not failures, f"{len(failures)} of {N_MUTANTS} mutants misbehaved:\n" + "\n".join(failures[:10])
    assert started == []
    assert accepted < N_MUTANTS // 4  # the fuzzer really produces bad files


def test_byte_mutated_scenarios_fail_with_one_line_and_start_nothing(tmp_path, monkeypatch, capsys):
    started: list[Any] = []
    monkeypatch.setattr(run_cli, "run_scenario", lambda *a, **k: started.append(a))
    files = byte_mutants()
    failures, accepted = _misbehaviours(files, tmp_path, capsys)
    assert not failures, f"{len(failures)} of {N_BYTE_MUTANTS} mutants misbehaved:\n" + "\n".join(failures[:10])
    assert started == []
    assert accepted < N_BYTE_MUTANTS // 2  # most byte mutations break the file
    not_utf8 = 0
    for _, data in files:
        try:
            data.decode("utf-8")
        except UnicodeDecodeError:
            not_utf8 += 1
    assert not_utf8 >= N_BYTE_MUTANTS // 4  # and many are not UTF-8 at all


def test_a_file_that_is_not_utf8_is_one_line_through_the_real_command(tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes("name: café\n".encode("latin-1"))
    proc = subprocess.run(
        [sys.executable, "-m", "heli_bringup.run", str(path), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 3 and len(lines) == 1 and "not UTF-8" in lines[0] and str(path) in lines[0], proc.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "text, needle",
    [
        ("name: t\nloop: controller\ncontroller: {theta_gains: {k3: .inf}}\n", "k3"),
        ("name: t\nloop: controller\ncontroller: {theta_gains: {k3: 12.0}}\n", "field 'estimator' is required"),
        ("name: t\n1: 2\n", "keys must be strings"),
    ],
)
def test_known_bad_inputs_through_the_real_command(tmp_path, text, needle):
    path = tmp_path / "bad.yaml"
    path.write_text(text, encoding="utf-8")
    proc = subprocess.run(
        [sys.executable, "-m", "heli_bringup.run", str(path), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 3 and len(lines) == 1 and needle in lines[0], proc.stderr
    assert not (tmp_path / "o").exists()


def test_weird_values_cover_non_finite_numbers():
    assert any(isinstance(v, float) and math.isnan(v) for v in WEIRD_VALUES)
