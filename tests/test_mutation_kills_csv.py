"""Fast unit tests of the CSV importer's range checks (`csv_episodes`) for `make
mutation`: a mapping and a CSV file written here, read by `load_mapping` and
`episodes_of` directly (no campaign folder written), against the sensor's full scale
computed here from g0 and degrees; the CLI refusals are in test_input_bounds.py."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from punctures.datasets.csv_episodes import checked_integers, episodes_of
from punctures.datasets.csv_mapping import load_mapping
from punctures.errors import InvalidInput

G0 = 9.80665


def _files(tmp_path: Path, rows: list[str], extra: str = "", time: str | None = None) -> tuple:
    data = tmp_path / "lab" / "chamber2"
    data.mkdir(parents=True)
    csv = data / "t.csv"
    csv.write_text("\n".join(["time_ms,trial,ax,ay,az,gx,gy,gz", *rows]) + "\n")
    mapping = tmp_path / "lab.yaml"
    mapping.write_text(
        "campaign: lab\nroot: lab\nfiles: '**/*.csv'\n"
        + (time or "time: {column: time_ms, unit: ms}\n")
        + "columns:\n"
        "  accel_x: {column: ax, unit: g}\n  accel_y: {column: ay, unit: m/s^2}\n"
        "  accel_z: {column: az, unit: g}\n  gyro_x: {column: gx, unit: deg/s}\n"
        "  gyro_y: {column: gy, unit: rad/s}\n  gyro_z: {column: gz, unit: deg/s}\n"
        "labels:\n  chamber: {path: 'chamber(\\d+)'}\n  state: {value: working}\n" + extra
    )
    return load_mapping(mapping), csv


def _row(t: float, ax: str = "0.01", gx: str = "0.5", trial: str = "1", ay: str = "0.1") -> str:
    return f"{t},{trial},{ax},{ay},1.0,{gx},-0.5,0.1"


def test_values_at_the_full_scale_import_in_si_units(tmp_path: Path) -> None:
    rows = [_row(i, ax="-16" if i == 1 else "16", gx="2000" if i else "-2000") for i in range(4)]
    rows[2] = _row(2, ax="16", gx="2000", ay=f"{16 * G0!r}")
    mapping, csv = _files(tmp_path, rows)
    (ep,) = episodes_of(mapping, csv, "chamber2/t.csv")
    assert ep.signals["accel_x"].tolist() == pytest.approx([16 * G0, -16 * G0, 16 * G0, 16 * G0])
    assert ep.signals["accel_y"][2] == pytest.approx(16 * G0)
    assert ep.signals["gyro_x"].tolist() == pytest.approx(
        [-math.radians(2000)] + [math.radians(2000)] * 3
    )
    assert ep.t_ns.tolist() == [0, 1_000_000, 2_000_000, 3_000_000]
    assert ep.t_ns.dtype == np.int64


@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        ("ax", "16.001", "column 'ax' row 3: 16.001 g is outside the IMU's full scale of +-16 g (+-16 g); fix the value or declare the sensor's range as imu.accel_full_scale_g in the mapping"),
        ("ax", "-16.001", "column 'ax' row 3: -16.001 g is outside"),
        ("ax", "1e300", "column 'ax' row 3: 1e+300 g is outside"),
        ("gx", "2000.01", "column 'gx' row 3: 2000.01 deg/s is outside the IMU's full scale of +-2000 deg/s (+-2000 deg/s); fix the value or declare the sensor's range as imu.gyro_full_scale_dps"),
        ("gx", "-2000.01", "column 'gx' row 3: -2000.01 deg/s is outside"),
        ("ay", "157", "column 'ay' row 3: 157 m/s^2 is outside the IMU's full scale of +-16 g (+-156.906 m/s^2)"),
    ],
)  # fmt: skip
def test_a_value_beyond_the_full_scale_names_file_column_and_row(
    tmp_path: Path, column: str, value: str, message: str
) -> None:
    rows = [_row(i) for i in range(5)]
    rows[2] = _row(2, **{column: value})
    mapping, csv = _files(tmp_path, rows)
    with pytest.raises(InvalidInput) as e:
        episodes_of(mapping, csv, "chamber2/t.csv")
    assert e.value.field == str(csv)
    assert e.value.message.startswith(message), e.value.message


def test_a_declared_full_scale_is_the_limit_and_rows_count_over_episodes(tmp_path: Path) -> None:
    rows = [_row(i, trial="1") for i in range(3)] + [_row(i, trial="2") for i in range(3)]
    rows[4] = _row(1, trial="2", ax="4.5")
    extra = "episodes: {column: trial}\nimu: {accel_full_scale_g: 4, gyro_full_scale_dps: 250}\n"
    mapping, csv = _files(tmp_path, rows, extra)
    with pytest.raises(InvalidInput) as e:
        episodes_of(mapping, csv, "chamber2/t.csv")
    assert e.value.message.startswith(
        "column 'ax' row 5: 4.5 g is outside the IMU's full scale of +-4 g"
    )
    rows[4] = _row(1, trial="2", ax="4")
    rows[1] = _row(1, gx="250.5")
    csv.write_text("\n".join(["time_ms,trial,ax,ay,az,gx,gy,gz", *rows]) + "\n")
    with pytest.raises(InvalidInput, match=r"column 'gx' row 2: 250\.5 deg/s .* \+-250 deg/s"):
        episodes_of(mapping, csv, "chamber2/t.csv")
    rows[1] = _row(1, gx="250")
    csv.write_text("\n".join(["time_ms,trial,ax,ay,az,gx,gy,gz", *rows]) + "\n")
    one, two = episodes_of(mapping, csv, "chamber2/t.csv")
    assert two.signals["accel_x"][1] == pytest.approx(4 * G0)
    assert one.signals["gyro_x"][1] == pytest.approx(math.radians(250))


@pytest.mark.parametrize(("cell", "what"), [("", "empty or non-finite"), ("nan", "empty or non-finite"), ("inf", "empty or non-finite"), ("abc", "is not numeric")])  # fmt: skip
def test_cells_that_are_not_finite_numbers_are_refused(
    tmp_path: Path, cell: str, what: str
) -> None:
    rows = [_row(i) for i in range(4)]
    rows[1] = _row(1, ax=cell)
    mapping, csv = _files(tmp_path, rows)
    with pytest.raises(InvalidInput) as e:
        episodes_of(mapping, csv, "chamber2/t.csv")
    assert e.value.message.startswith(f"column 'ax' {what}") or what in e.value.message


def test_times_from_a_rate_and_beyond_int64_refused(tmp_path: Path) -> None:
    rows = [_row(i) for i in range(3)]
    mapping, csv = _files(tmp_path, rows, time="rate_hz: 400\n")
    (ep,) = episodes_of(mapping, csv, "chamber2/t.csv")
    assert ep.t_ns.tolist() == [0, 2_500_000, 5_000_000]
    rows = [_row(0), _row(1), _row(1e300)]
    csv.write_text("\n".join(["time_ms,trial,ax,ay,az,gx,gy,gz", *rows]) + "\n")
    mapping2 = tmp_path / "lab.yaml"
    mapping2.write_text(
        mapping2.read_text().replace("rate_hz: 400", "time: {column: time_ms, unit: ms}")
    )
    with pytest.raises(InvalidInput) as e:
        episodes_of(load_mapping(mapping2), csv, "chamber2/t.csv")
    assert e.value.field == f"{csv}: column 'time_ms'"
    assert e.value.message.startswith("time in ns at sample 3: 1e+306 does not fit the int64 range")


def test_checked_integers_rounds_and_refuses_what_does_not_fit() -> None:
    lo, hi = -(2**31), 2**31 - 1
    got = checked_integers(np.array([hi + 0.4, lo - 0.4, 2.5, -2.5, 0.6]), np.int32, "x", "w")
    assert got.dtype == np.int32 and got.tolist() == [hi, lo, 2, -2, 1]
    for bad, at in [(hi + 0.6, 2), (lo - 0.6, 2), (float("nan"), 2), (float("inf"), 2)]:
        with pytest.raises(InvalidInput) as e:
            checked_integers(np.array([0.0, bad, 1e12]), np.int32, "acceleration", "f.csv")
        assert e.value.field == "f.csv"
        assert e.value.message == (
            f"acceleration at sample {at}: {bad:g} does not fit the int32 range "
            f"[{lo}, {hi}] it is stored as"
        )
    assert checked_integers(np.array([127.0, -128.0]), np.int8, "x", "w").tolist() == [127, -128]
    with pytest.raises(
        InvalidInput, match=r"x at sample 1: 128 does not fit the int8 range \[-128, 127\]"
    ):
        checked_integers(np.array([128.0]), np.int8, "x", "w")


def test_times_count_from_the_first_sample_at_any_rate(tmp_path: Path) -> None:
    rows = [_row(5 + i) for i in range(3)]
    mapping, csv = _files(tmp_path, rows)
    (ep,) = episodes_of(mapping, csv, "chamber2/t.csv")
    assert ep.t_ns.tolist() == [0, 1_000_000, 2_000_000]
    m = tmp_path / "lab.yaml"
    m.write_text(m.read_text().replace("time: {column: time_ms, unit: ms}", "rate_hz: 300"))
    (ep,) = episodes_of(load_mapping(m), csv, "chamber2/t.csv")
    assert ep.t_ns.tolist() == [0, round(1e9 / 300), round(2e9 / 300)]


def test_the_last_chamber_is_a_chamber(tmp_path: Path) -> None:
    _, csv = _files(tmp_path, [_row(i) for i in range(3)])
    m = tmp_path / "lab.yaml"
    m.write_text(m.read_text().replace("{path: 'chamber(\\d+)'}", "{value: 7}"))
    (ep,) = episodes_of(load_mapping(m), csv, "chamber2/t.csv")
    assert ep.labels["chamber"] == 7


def test_an_imported_episode_gets_the_protocols_valve_times_and_its_whole_length(
    tmp_path: Path,
) -> None:
    """Without recorded valve columns the events are the protocol's commands from the
    episode's clock (an opening at each start, a closing at start + duration), and an
    episode shorter than the protocol still lasts the protocol's duration."""
    from punctures.datasets.csv_episodes import condition_of, to_stream

    mapping, csv = _files(tmp_path, [_row(i) for i in range(3)])
    (ep,) = episodes_of(mapping, csv, "chamber2/t.csv")
    chamber, condition = condition_of(ep.labels, "t.csv")
    clock = 5_000_000_000
    stream = to_stream(mapping, ep, chamber, condition, clock)
    expected = sorted(
        (clock + round(at * 1e6), int(cmd.valve), is_open)
        for cmd in mapping.protocol.commands
        for at, is_open in ((cmd.start_ms, True), (cmd.start_ms + cmd.duration_ms, False))
    )
    got = sorted(
        zip(
            stream.valves.t_ns.tolist(),
            stream.valves.valve.tolist(),
            stream.valves.is_open.tolist(),
            strict=True,
        )
    )
    assert got == expected and set(stream.valves.chamber.tolist()) == {chamber}
    assert stream.end_ns == clock + round(mapping.protocol.duration_ms * 1e6)


@pytest.mark.parametrize(("chamber", "ok"), [(7, True), (1, True), (8, False), (0, False)])
def test_the_labelled_chamber_is_checked_against_one_to_seven(chamber: int, ok: bool) -> None:
    from punctures.datasets.csv_episodes import condition_of

    labels = {"chamber": chamber, "state": "punctured", "diameter_mm": 1.06}
    if ok:
        got, condition = condition_of(labels, "t.csv")
        assert got == chamber and condition.failed_chambers == (chamber,)
    else:
        with pytest.raises(InvalidInput, match="is not a number 1-7"):
            condition_of(labels, "t.csv")
