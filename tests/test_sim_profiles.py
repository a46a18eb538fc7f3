"""Rig profiles: the versioned YAML of a simulated rig, its physical ranges, its explicit
rig unit, and the profile's name and sha256 carried by recordings, campaigns and catalogs."""

from __future__ import annotations

import dataclasses
import hashlib
import re
from pathlib import Path

import numpy as np
import pytest
from recorder_helpers import SMALL_PLAN, build_args, run_cli, write_plan

from punctures.errors import InvalidInput
from punctures.recorder import mcap_format as fmt
from punctures.recorder.conditions import Condition
from punctures.recorder.kinds import N_CHAMBERS
from punctures.recorder.mcap_scan import scan_mcap
from punctures.recorder.plans import load_plan
from punctures.recorder.protocols import Protocol
from punctures.recorder.rig import EpisodeRequest
from punctures.recorder.rigs import open_rig
from punctures.recorder.runner import record_campaign
from punctures.recorder.sim import SimParams, SimulatedRig, profiles
from punctures.recorder.sim.params import (
    MechanicalParams,
    check_physical,
    param_ranges,
    physical_range,
)
from punctures.recorder.sim.profiles import (
    Provenance,
    RigProfile,
    builtin_profiles,
    load_profile,
    profile_sha256,
    profile_text,
    save_profile,
    uncalibrated_profile,
)
from punctures.recorder.sim.unit_spec import RigUnitSpec
from punctures.yamlio import dump_yaml, load_yaml

DOCS = Path(__file__).resolve().parents[1] / "docs" / "simulator.md"
RECIPE = "name: small\nselect: {chambers: [2, 3]}\nsplits: {ratios: {test: 1.0}}\nrequire: {min_episodes: 1}\n"


def _leaves(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        out |= _leaves(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v}
    return out


def _moved_unit(seed: int = 0, factor: float = 1.3) -> RigUnitSpec:
    """The unit of seed `seed` with its chambers' volumes and stiffnesses moved."""
    spec = RigUnitSpec.of(SimulatedRig(seed=seed).unit)
    chambers = tuple(
        dataclasses.replace(
            c,
            volume_ml=c.volume_ml * factor,
            stiffness_nm_per_rad=c.stiffness_nm_per_rad * factor,
            inlet_open_delay_ms=9.0,
        )
        for c in spec.chambers
    )
    return dataclasses.replace(spec, chambers=chambers)


def _profile(unit: RigUnitSpec | None = None) -> RigProfile:
    mech = dataclasses.replace(MechanicalParams(), damping_s=0.008)
    return RigProfile(
        name="bench-a",
        description="a test rig",
        params=dataclasses.replace(SimParams(), mechanics=mech),
        unit=unit,
        provenance=Provenance(
            method="sim fit", targets={"rms": 0.1}, seed=3, recordings=("ab" * 32,), log="ok"
        ),
    )


# -- ranges ---------------------------------------------------------------------------


def test_every_parameter_has_a_range_holding_its_default():
    ranges = param_ranges()
    defaults = _leaves(SimParams().to_dict())
    assert set(ranges) == set(defaults)
    for key, rng in ranges.items():
        assert rng.low <= defaults[key] <= rng.high, key
        assert rng.why and rng.low < rng.high, key
    assert check_physical(SimParams()) == SimParams()
    assert physical_range(MechanicalParams, "damping_s").unit == "s"


def test_the_docs_table_gives_every_range():
    """docs/simulator.md section 6 lists each parameter with the range the code holds."""
    text = DOCS.read_text("utf-8")
    for key, rng in param_ranges().items():
        row = next((line for line in text.splitlines() if line.startswith(f"| `{key}` |")), None)
        assert row is not None, f"{key} missing from the parameter table"
        cells = [c.strip() for c in row.split("|")]
        span = re.match(r"(\S+) to (\S+)", cells[3])
        assert span is not None, f"{key}: no range in {cells[3]!r}"
        assert (float(span[1]), float(span[2])) == (rng.low, rng.high), f"{key}: {cells[3]!r}"
        assert cells[4].startswith(rng.source.value), key


# -- the file -------------------------------------------------------------------------


def test_round_trip_with_an_explicit_unit(tmp_path):
    profile = _profile(_moved_unit())
    path = tmp_path / "bench.yaml"
    saved = save_profile(profile, path)
    loaded = load_profile(path)
    assert loaded == profile == saved
    assert loaded.sha256 == profile_sha256(path) == hashlib.sha256(path.read_bytes()).hexdigest()
    assert loaded.provenance is not None and loaded.provenance.recordings == ("ab" * 32,)
    with pytest.raises(InvalidInput, match="already exists"):
        save_profile(profile, path)
    assert load_profile(path).sha256 == loaded.sha256  # the refused save changed nothing
    other = dataclasses.replace(profile, description="changed")
    assert save_profile(other, path, overwrite=True).sha256 != loaded.sha256


def test_builtin_uncalibrated_is_the_defaults():
    """The shipped file states every parameter, at its default (see `uncalibrated_profile`)."""
    assert "uncalibrated" in builtin_profiles()
    p = load_profile("uncalibrated")
    assert p.params == SimParams() and p.unit is None and p.name == "uncalibrated"
    assert p == uncalibrated_profile()
    shipped = Path(profiles.__file__).parents[1] / "builtin" / "profiles" / "uncalibrated.yaml"
    assert shipped.read_text("utf-8") == profile_text(uncalibrated_profile())
    assert p.sha256 == profile_sha256(shipped)


def test_every_key_is_optional(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(
        "format: punctures-rig-profile\nversion: 1\nname: x\nparams: {mechanics: {damping_s: 0.01}}\n"
    )
    p = load_profile(path)
    assert p.params.mechanics.damping_s == 0.01
    assert p.params.pneumatics == SimParams().pneumatics and p.provenance is None


def _text(**changes: object) -> str:
    doc = _profile(_moved_unit()).to_dict()
    for key, value in changes.items():
        *parents, last = key.split("__")
        d = doc
        for k in parents:
            d = d[k]
        d[last] = value
    return dump_yaml(doc)


@pytest.mark.parametrize(
    ("changes", "expected"),
    [
        ({"params__mechanics__dampin_s": 0.01}, r"params\.mechanics\.dampin_s: unknown field"),
        ({"paramz": {}}, r"paramz: unknown field"),
        (
            {"params__mechanics__damping_s": 5.0},
            r"params\.mechanics\.damping_s: 5\.0 is outside the allowed range \[0\.001, 0\.03\] s",
        ),
        (
            {
                "params__pneumatics__chamber_volume_ml": 2.0,
                "params__pneumatics__line_volume_ml": 2.0,
            },
            r"params\.pneumatics\.line_volume_ml: 2 mL is not below the chamber's volume",
        ),
        ({"version": 2}, r"version: 2 is not a profile version"),
        ({"version": True}, r"version: True is not a profile version"),
        ({"format": "punctures-plan"}, r"format: 'punctures-plan' is not"),
        (
            {"unit__imu__accel_offset_mg": [0.0, 200.0, 0.0]},
            r"unit\.imu\.accel_offset_mg\[1\]: 200\.0 is outside .* mg",
        ),
        ({"unit__chambers": []}, r"unit\.chambers: expected a list of 7 chambers"),
        (
            {"provenance__recordings": ["abc"]},
            r"provenance\.recordings\[0\]: 'abc' is not a sha256",
        ),
    ],
)
def test_bad_profile_is_one_line_exit_2(tmp_path, capsys, changes, expected):
    path = tmp_path / "bad.yaml"
    path.write_text(_text(**changes))
    code, _, err = run_cli(["rig", "describe", "--rig", f"sim:profile={path}"], capsys)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and str(path) in err, err
    assert re.search(expected, err), err


def test_missing_profile_and_bad_spec_exit_2(tmp_path, capsys):
    code, _, err = run_cli(["rig", "describe", "--rig", f"sim:profile={tmp_path}/no.yaml"], capsys)
    assert code == 2 and "neither a built-in profile" in err and "uncalibrated" in err
    code, _, err = run_cli(["rig", "describe", "--rig", "sim:speed=2"], capsys)
    assert code == 2 and "profile=NAME|FILE" in err
    aliased = tmp_path / "alias.yaml"
    aliased.write_text("format: punctures-rig-profile\nversion: 1\nname: &n x\ndescription: *n\n")
    code, _, err = run_cli(["rig", "describe", "--rig", f"sim:profile={aliased}"], capsys)
    assert code == 2 and "aliases" in err


# -- the rig ----------------------------------------------------------------------------


REQUESTS = [EpisodeRequest(Protocol(), c, Condition()) for c in (2, 5)]


def test_explicit_unit_replaces_the_seed_drawn_one():
    unit = _moved_unit(seed=0)
    profile = _profile(unit)
    a, b = SimulatedRig(seed=0, profile=profile), SimulatedRig(seed=7, profile=profile)
    want = unit.rig_unit()
    for rig in (a, b):  # the unit is the profile's whatever the seed
        np.testing.assert_allclose(rig.unit.volume_m3, want.volume_m3)
        np.testing.assert_allclose(rig.unit.open_delay_s, want.open_delay_s)
        np.testing.assert_allclose(rig.unit.imu.accel_matrix, want.imu.accel_matrix)
    seeded = SimulatedRig(seed=0, params=profile.params)
    np.testing.assert_allclose(a.unit.volume_m3, seeded.unit.volume_m3 * 1.3)
    assert a.unit.open_delay_s[:, 0] == pytest.approx([9e-3] * N_CHAMBERS)
    sa = list(a.run_many(REQUESTS))
    ss = list(seeded.run_many(REQUESTS))
    assert not np.array_equal(sa[0].imu.accel_counts, ss[0].imu.accel_counts)
    params = a.describe().parameters
    assert params["profile"] == {"name": "bench-a", "sha256": ""}
    assert RigUnitSpec.from_dict(params["unit"]) == unit
    assert SimulatedRig(seed=0, profile=_profile()).describe().parameters["unit"] == "seed"


def test_rig_describe_names_the_profile(tmp_path, capsys):
    path = tmp_path / "bench.yaml"
    sha = save_profile(_profile(_moved_unit()), path).sha256
    code, out, err = run_cli(["rig", "describe", "--rig", f"sim:profile={path}"], capsys)
    assert code == 0, err
    assert f"rig profile: bench-a (sha256 {sha}); rig unit: stated by the profile" in out
    code, out, _ = run_cli(["rig", "describe"], capsys)
    assert "rig profile: uncalibrated" in out and "rig unit: seed" in out


def test_default_spec_is_the_uncalibrated_profile_bit_for_bit():
    with open_rig("sim", seed=4) as rig:
        a = list(rig.run_many(REQUESTS))
        assert rig.describe().parameters["profile"]["name"] == "uncalibrated"
    b = list(SimulatedRig(seed=4).run_many(REQUESTS))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.imu.accel_counts, y.imu.accel_counts)
        np.testing.assert_array_equal(x.imu.gyro_counts, y.imu.gyro_counts)


# -- recordings, campaigns, catalogs ------------------------------------------------------


def test_profile_named_in_recording_check_and_catalog(tmp_path, capsys):
    path = tmp_path / "bench.yaml"
    sha = save_profile(_profile(_moved_unit()), path).sha256
    plan = write_plan(tmp_path, SMALL_PLAN)
    out = tmp_path / "rec"
    record_campaign(load_plan(plan), out, rig_spec=f"sim:profile={path}", limit=3)
    manifest = load_yaml(out / "campaign.yaml")
    assert (manifest["rig"], manifest["profile"], manifest["profile_sha256"]) == (
        "sim",
        "bench-a",
        sha,
    )
    session = scan_mcap(out / "session-0001.mcap").metadata[fmt.METADATA_SESSION]
    assert (session["rig_profile"], session["rig_profile_sha256"]) == ("bench-a", sha)
    code, text, _ = run_cli(["recordings", "check", str(out)], capsys)
    assert f"rig profile: bench-a (sha256 {sha})" in text
    recipe = tmp_path / "small.yaml"
    recipe.write_text(RECIPE)
    catalog = tmp_path / "catalog.yaml"
    code, _, err = run_cli(build_args(recipe, out, catalog), capsys)
    assert code == 0, err
    (source,) = load_yaml(catalog)["datasets"][0]["sources"]
    assert (source["rig_profile"], source["rig_profile_sha256"]) == ("bench-a", sha)


def test_resume_with_another_profile_is_refused(tmp_path, capsys):
    path = tmp_path / "bench.yaml"
    save_profile(_profile(), path)
    plan = write_plan(tmp_path, SMALL_PLAN)
    out = tmp_path / "rec"
    record_campaign(load_plan(plan), out, rig_spec="sim", limit=2)
    # the same rig named another way is the same campaign
    record_campaign(load_plan(plan), out, rig_spec="sim:profile=uncalibrated", resume=True, limit=1)
    before = sorted(p.name for p in out.iterdir())
    code, _, err = run_cli(
        ["record", str(plan), "--out", str(out), "--resume", "--rig", f"sim:profile={path}"], capsys
    )
    assert code == 2 and "rig profile differs" in err, err
    assert sorted(p.name for p in out.iterdir()) == before


def test_reproduce_refuses_a_bad_profile_before_writing(tmp_path, capsys):
    out = tmp_path / "rep"
    code, _, err = run_cli(["reproduce", "--out", str(out), "--profile", "no-such"], capsys)
    assert code == 2 and "neither a built-in profile" in err
    assert not out.exists()
