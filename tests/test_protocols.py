"""Protocols and conditions as data: the paper's defaults and one clear error per mistake."""

from __future__ import annotations

import pytest

from punctures.errors import InvalidInput
from punctures.recorder.conditions import Condition, parse_puncture
from punctures.recorder.protocols import (
    LOCALISATION,
    SEVERITY,
    Protocol,
    get_protocol,
    load_protocol,
)


def test_paper_defaults():
    assert (LOCALISATION.inflate_ms, LOCALISATION.delay_ms, LOCALISATION.deflate_ms) == (
        20,
        500,
        20,
    )
    assert LOCALISATION.deflate_pulses == 1 and SEVERITY.deflate_pulses == 4
    assert SEVERITY.record_pressure and not LOCALISATION.record_pressure
    assert (
        LOCALISATION.perturbation_ms == 540
    )  # 7 chambers: 3.78 s of perturbation, the paper's sweep
    starts = [c.start_ms for c in SEVERITY.commands]
    assert starts == [200, 720, 820, 920, 1020]


@pytest.mark.parametrize(
    ("fields", "field", "hint"),
    [
        ({"delay_ms": -1}, "delay_ms", "[0, 60000]"),
        ({"inflate_ms": 0}, "inflate_ms", "(0, 1000]"),
        ({"deflate_ms": 5000}, "deflate_ms", "(0, 1000]"),
        ({"deflate_pulses": 0}, "deflate_pulses", "[1, 20]"),
        ({"deflate_pulses": 2.5}, "deflate_pulses", "whole number"),
        ({"tail_ms": float("nan")}, "tail_ms", "range"),
        ({"deflate_pulses": 4, "deflate_spacing_ms": 10}, "deflate_spacing_ms", "exceed"),
        ({"delay_ms": "long"}, "delay_ms", "number"),
    ],
)
def test_bad_durations_name_the_field_and_range(fields, field, hint):
    with pytest.raises(InvalidInput) as err:
        Protocol(**fields)
    assert err.value.field == field
    assert hint in err.value.message


def test_unknown_protocol_field_is_refused():
    with pytest.raises(InvalidInput) as err:
        Protocol.from_dict({"delay_msec": 400})
    assert err.value.field == "protocol.delay_msec"
    assert "known fields" in err.value.message


def test_protocol_from_yaml_with_base(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("base: severity\ndeflate_spacing_ms: 150\n")
    p = load_protocol(str(path))
    assert p.deflate_pulses == 4 and p.deflate_spacing_ms == 150
    assert load_protocol("localisation", {"delay_ms": 400}).delay_ms == 400
    with pytest.raises(InvalidInput, match=r"protocol\.delay_ms"):
        load_protocol(str(path), {"delay_ms": -3})
    with pytest.raises(InvalidInput, match="built-in"):
        get_protocol("wiggle")


@pytest.mark.parametrize("bad", [{13: 1.0}, {0: 1.0}, {3: 0.0}, {3: -1.0}, {3: 7.5}, {"x": 1.0}])
def test_bad_conditions_are_refused(bad):
    with pytest.raises(InvalidInput):
        Condition(bad)


def test_condition_labels():
    c = Condition({5: 1.3, 3: 0.51}, contact=True)
    assert c.failed_chambers == (3, 5)
    assert c.diameter_mm(3) == 0.51 and c.diameter_mm(4) == 0.0
    assert parse_puncture("3:1.06") == (3, 1.06)
    for spec in ("3", "x:1", "3:abc", "13:1.0", "3:0"):  # 13: beyond any actuator
        with pytest.raises(InvalidInput):
            parse_puncture(spec)
