"""The Foxglove layout `punctures recordings layout` writes, checked against a recording.

Every topic and message path the layout names must exist in a recording: the recorded
topics' fields are resolved with the protobuf schema read from the file itself (through
the `mcap` package, not our scanner); paths on a User Script's output topic are resolved
against the script's declared output type, and the fields each script reads against its
input topic's schema. The scripts' conversions are then evaluated on the recorded
messages and must give the toolkit's own SI values (`punctures.recorder.units`).
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from recorder_helpers import cli_output, write_plan

from punctures.recorder import messages as msg
from punctures.recorder import units
from punctures.recorder.session_reader import decode_channel, read_session

PATH = re.compile(r"^(?P<topic>/[\w/]+)(?P<filters>(?:\{[^}]*\})*)(?P<fields>(?:\.\w+|\[\d+\])*)$")
FILTER = re.compile(r"\{(\w+)==(-?\d+)\}")
SCRIPT_OUTPUT = re.compile(r'export const output = "([^"]+)";')
SCRIPT_INPUTS = re.compile(r"export const inputs = \[([^\]]*)\];")
OUTPUT_TYPE = re.compile(r"type Output = \{([^}]*)\};")
RETURNED = re.compile(r"^\s+(\w+): (.+),$", re.M)
READS = re.compile(r"\bm\.(\w+)(\[(\d+)\])?")


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("foxglove")
    code, _, err = cli_output(["record", str(write_plan(tmp)), "--out", str(tmp / "rec")])
    assert code == 0, err
    return tmp / "rec"


def _schemas(path: Path) -> tuple[dict[str, Any], dict[str, dict[str, str]]]:
    """topic -> protobuf message class, and topic -> channel metadata, from the file."""
    from mcap.reader import make_reader

    with path.open("rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None
    classes, meta = {}, {}
    for ch in summary.channels.values():
        schema = summary.schemas[ch.schema_id]
        assert schema.encoding == "protobuf"
        pool = descriptor_pool.DescriptorPool()
        for f in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
            pool.Add(f)
        classes[ch.topic] = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
        meta[ch.topic] = dict(ch.metadata)
    return classes, meta


def _resolve(descriptor: Any, fields: str, where: str, n_items: int) -> list[str]:
    """Problems of a field path (`.a.b[2]`) in a protobuf message descriptor."""
    problems = []
    for part in re.findall(r"\.\w+|\[\d+\]", fields):
        if part.startswith("."):
            if descriptor is None or part[1:] not in descriptor.fields_by_name:
                problems.append(f"{where}: no field {part[1:]!r}")
                return problems
            field = descriptor.fields_by_name[part[1:]]
            repeated = field.is_repeated if hasattr(field, "is_repeated") else field.label == 3
            descriptor = field.message_type
        else:
            if not repeated:
                problems.append(f"{where}: {part} indexes a field that is not a list")
            elif int(part[1:-1]) >= n_items:
                problems.append(f"{where}: {part} is past the {n_items} items recorded")
    return problems


def layout_problems(layout: dict[str, Any], recording: Path) -> list[str]:
    """Everything the layout names that the recording (or a script of it) does not have."""
    classes, meta = _schemas(recording)
    chambers = int(meta.get("/pressure", {}).get("chambers", "7"))
    scripts = {}
    problems = []
    for node_id, node in layout["userNodes"].items():
        src = node["sourceCode"]
        out = SCRIPT_OUTPUT.search(src)
        inputs = SCRIPT_INPUTS.search(src)
        typed = OUTPUT_TYPE.search(src)
        if not (out and inputs and typed):
            problems.append(f"script {node_id}: no output, inputs or Output type")
            continue
        topics = [t.strip().strip('"') for t in inputs.group(1).split(",")]
        for topic in topics:
            if topic not in classes:
                problems.append(f"script {node_id}: input {topic} is not in the recording")
                continue
            for field, _, index in READS.findall(src):
                n = int(index) + 1 if index else 0
                where = f"script {node_id} reads m.{field}"
                problems += _resolve(
                    classes[topic].DESCRIPTOR,
                    f".{field}" + (f"[{index}]" if index else ""),
                    where,
                    chambers if n else 0,
                )
        scripts[out.group(1)] = set(re.findall(r"(\w+): number;", typed.group(1)))
    paths: list[str] = []
    for panel_id, config in layout["configById"].items():
        paths += [p["value"] for p in config.get("paths", [])]
        if "topicPath" in config:
            paths.append(config["topicPath"])
        assert panel_id.split("!")[0] in {"Plot", "StateTransitions", "RawMessages"}
    assert paths, "the layout names no message path"
    for value in paths:
        m = PATH.match(value)
        if m is None:
            problems.append(f"{value}: not a message path")
            continue
        topic, filters, fields = m["topic"], m["filters"], m["fields"]
        if topic in scripts:
            if filters or fields[1:] not in scripts[topic]:
                problems.append(f"{value}: the script's output has no field {fields[1:]!r}")
            continue
        if topic not in classes:
            problems.append(f"{value}: topic {topic} is not in the recording")
            continue
        descriptor = classes[topic].DESCRIPTOR
        for name, number in FILTER.findall(filters):
            field = descriptor.fields_by_name.get(name)
            if field is None:
                problems.append(f"{value}: filter on a missing field {name!r}")
            elif (
                field.enum_type is not None and int(number) not in field.enum_type.values_by_number
            ):
                problems.append(f"{value}: {number} is no value of {field.enum_type.name}")
        problems += _resolve(descriptor, fields, value, chambers)
    return problems


def _layout(recording: Path, tmp_path: Path) -> dict[str, Any]:
    out = tmp_path / "layout.json"
    args = ["recordings", "layout", str(recording), "--out", str(out), "--json"]
    code, stdout, err = cli_output(args)
    assert code == 0, err
    written = json.loads(stdout)
    assert written["layout"] == str(out) and written["bytes"] == out.stat().st_size
    return json.loads(out.read_text("utf-8"))


def test_every_path_of_the_layout_is_in_the_recording(recording: Path, tmp_path: Path) -> None:
    layout = _layout(recording, tmp_path)
    assert layout_problems(layout, recording / "session-0001.mcap") == []
    # what it shows: IMU, pressure, force, valves and the episode boundaries
    paths = " ".join(p["value"] for c in layout["configById"].values() for p in c.get("paths", []))
    for topic in ("/studio_script/imu_si", "/studio_script/pressure_kpa", "/valves{", "/episodes"):
        assert topic in paths
    assert "/studio_script/tip_force_n.force" in paths
    assert layout["layout"] and set(layout) >= {"configById", "userNodes", "globalVariables"}


def test_the_check_finds_what_a_recording_lacks(recording: Path, tmp_path: Path) -> None:
    """The checker is not a rubber stamp: a wrong field, filter, index or topic is named."""
    layout = _layout(recording, tmp_path)
    plot = layout["configById"]["Plot!accel"]
    plot["paths"] += [
        {"value": "/studio_script/imu_si.accel_w"},
        {"value": "/valves{chamber==1}{valve==9}.open"},
        {"value": "/pressure.counts[7]"},
        {"value": "/imu.accel_scale.x"},
        {"value": "/camera.image"},
    ]
    node = next(iter(layout["userNodes"].values()))
    node["sourceCode"] = node["sourceCode"].replace("m.accel_x *", "m.accel_q *")
    problems = layout_problems(layout, recording / "session-0001.mcap")
    assert len(problems) == 6, problems
    for needle in ("accel_w", "valve==9", "[7]", "accel_scale.x", "/camera", "accel_q"):
        assert any(needle in p for p in problems), (needle, problems)


def test_the_scripts_convert_as_the_toolkit_does(recording: Path, tmp_path: Path) -> None:
    """Each script's returned expressions (TypeScript arithmetic that is Python too),
    evaluated on recorded messages, give `units`' SI values."""
    layout = _layout(recording, tmp_path)
    session = recording / "session-0001.mcap"
    classes, _ = _schemas(session)
    read = read_session(session)
    n = 50
    imu = decode_channel(read.channel("/imu"), msg.IMU)[:n]
    pressure = decode_channel(read.channel("/pressure"), msg.pressure_layout(7))[:n]
    force = decode_channel(read.channel("/tip_force"), msg.FORCE)[:n]
    kpa = units.pressure_kpa(pressure)
    expect = {
        "imu_si": dict(zip(units.IMU_AXES, units.imu_si(imu), strict=True)),
        "pressure_kpa": {f"chamber_{c}": kpa[:, c - 1] for c in range(1, 8)},
        "tip_force_n": {"force": units.force_n(force)},
    }
    checked = 0
    for node in layout["userNodes"].values():
        src = node["sourceCode"]
        topic = SCRIPT_INPUTS.search(src).group(1).strip('"')
        rows = read.channel(topic)
        messages = [classes[topic].FromString(rows.payload(i)) for i in range(n)]
        for field, expr in RETURNED.findall(src):
            got = np.array([eval(expr, {}, {"m": m}) for m in messages])
            np.testing.assert_allclose(got, expect[node["name"]][field], rtol=1e-12)
            checked += 1
    assert checked == 6 + 7 + 1


def test_layout_refuses_what_is_no_recording(tmp_path: Path) -> None:
    code, _, err = cli_output(["recordings", "layout", str(tmp_path / "none.mcap")])
    assert code == 2 and "no session file there" in err
    out = tmp_path / "missing" / "layout.json"
    code, _, err = cli_output(["recordings", "layout", "--out", str(out)])
    assert code == 2 and "is not a folder" in err and not out.parent.exists()


def test_layout_without_a_recording_is_for_seven_chambers() -> None:
    code, out, _ = cli_output(["recordings", "layout"])
    assert code == 0
    paths = [p["value"] for p in json.loads(out)["configById"]["Plot!pressure"]["paths"]]
    assert paths == [f"/studio_script/pressure_kpa.chamber_{c}" for c in range(1, 8)]
