"""Rig profiles: a simulated rig's parameters (and optionally its one built unit) in a
versioned YAML file, `--rig sim:profile=NAME|FILE`.

    format: punctures-rig-profile
    version: 1
    name: uncalibrated
    description: ...
    params: {gas: {...}, pneumatics: {...}, ...}   # SimParams; every key optional
    unit: {chambers: [...], imu: {...}}            # optional: RigUnitSpec
    provenance: {method: ..., targets: {...}, ...} # optional: how it was made

A profile is identified by the sha256 of its file's bytes: recordings, campaigns and
catalog entries name the profile and that sha256, so a result can be traced to the exact
rig it was simulated on. Every value is checked against its physical range
(`params.check_physical`, `unit_spec`); an unknown key, a value out of range, another
format or version is refused with the key path and the file named. Built-in profiles
ship in `punctures/recorder/builtin/profiles/` (docs/simulator.md, "Rig profiles").
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from punctures.errors import InvalidInput
from punctures.recorder.sim.params import SimParams, check_physical
from punctures.recorder.sim.unit_spec import RigUnitSpec
from punctures.validate import check_int, from_mapping
from punctures.yamlio import dump_yaml, parse_yaml

FORMAT = "punctures-rig-profile"
VERSION = 1
DEFAULT_PROFILE = "uncalibrated"
MAX_PROFILE_BYTES = 1_000_000  # a profile is a few kB; anything this large is not one
_KEYS = ("format", "version", "name", "description", "params", "unit", "provenance")


@dataclass(frozen=True)
class Provenance:
    """How a profile was made, so that it can be made again."""

    method: str  # e.g. "defaults", "sim fit", "paper calibration"
    targets: dict[str, Any] = field(default_factory=dict)  # the numbers it was fitted to
    seed: int | None = None
    code_version: str = ""
    recordings: tuple[str, ...] = ()  # sha256 of each recording it was fitted to
    log: str = ""  # free-form summary of the run (objective, iterations, ...)

    def __post_init__(self) -> None:
        if not isinstance(self.method, str) or not self.method:
            raise InvalidInput("method", "give how the profile was made, e.g. 'sim fit'")
        if not isinstance(self.targets, dict):
            raise InvalidInput(
                "targets", f"expected a mapping of named targets, got {self.targets!r}"
            )
        if self.seed is not None:
            check_int("seed", self.seed, 0, 2**63 - 1)
        if not isinstance(self.code_version, str) or not isinstance(self.log, str):
            raise InvalidInput("code_version", "code_version and log are text")
        recordings = tuple(self.recordings)
        for i, digest in enumerate(recordings):
            if not (isinstance(digest, str) and len(digest) == 64 and _is_hex(digest)):
                raise InvalidInput(
                    f"recordings[{i}]", f"{digest!r} is not a sha256 (64 hex digits)"
                )
        object.__setattr__(self, "recordings", recordings)

    def to_dict(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "targets": dict(self.targets),
            "seed": self.seed,
            "code_version": self.code_version,
            "recordings": list(self.recordings),
            "log": self.log,
        }


@dataclass(frozen=True)
class RigProfile:
    """A simulated rig: its parameters and, when given, its one built unit.

    Without `unit` the rig's unit (chamber-to-chamber and valve-to-valve spread, the IMU
    part) is drawn from the seed as always; with it, that unit is used for every seed and
    the seed draws only the episodes' variation and noise. `sha256` and `source` say
    which file it was loaded from (empty for a profile built in memory).
    """

    name: str
    description: str = ""
    params: SimParams = field(default_factory=SimParams)
    unit: RigUnitSpec | None = None
    provenance: Provenance | None = None
    sha256: str = field(default="", compare=False)
    source: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip() or "\n" in self.name:
            raise InvalidInput("name", f"give the profile a one-line name, got {self.name!r}")
        if not isinstance(self.description, str):
            raise InvalidInput("description", f"expected text, got {self.description!r}")
        check_physical(self.params, "params")
        n = self.params.mechanics.chambers
        if self.unit is not None and len(self.unit.chambers) != n:
            raise InvalidInput(
                "unit.chambers",
                f"states {len(self.unit.chambers)} chambers, but params.mechanics.chambers "
                f"is {n}; state one per chamber of the actuator",
            )

    def to_dict(self) -> dict[str, Any]:
        """The YAML form, every parameter written out."""
        out: dict[str, Any] = {
            "format": FORMAT,
            "version": VERSION,
            "name": self.name,
            "description": self.description,
            "params": self.params.to_dict(),
        }
        if self.unit is not None:
            out["unit"] = self.unit.to_dict()
        if self.provenance is not None:
            out["provenance"] = self.provenance.to_dict()
        return out

    def ref(self) -> dict[str, str]:
        """What a recording or catalog entry names: the profile and its file's sha256."""
        return {"name": self.name, "sha256": self.sha256}


def uncalibrated_profile() -> RigProfile:
    """The built-in `uncalibrated` profile as the code defines it: the file
    `builtin/profiles/uncalibrated.yaml` is this, saved (a test holds them equal; after a
    change to `SimParams` rewrite it with `save_profile(uncalibrated_profile(), path,
    overwrite=True)`, which gives it a new sha256, as the rig changed)."""
    return RigProfile(
        name=DEFAULT_PROFILE,
        description=(
            "The simulator's own values: datasheet figures, physics and estimates for a cast "
            "silicone actuator of the paper's size (docs/simulator.md section 6). Fitted to "
            "nothing; the rig unit is drawn from the seed."
        ),
        params=SimParams(),
        provenance=Provenance(
            method="defaults",
            log="SimParams() as written in recorder/src/sim/params.py; no fit",
        ),
    )


def builtin_profiles() -> tuple[str, ...]:
    """Names of the profiles shipped with the package."""
    folder = resources.files("punctures.recorder") / "builtin" / "profiles"
    return tuple(
        sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml"))
    )


def with_chambers(profile: RigProfile, n_chambers: int) -> RigProfile:
    """`profile`'s rig with an `n_chambers` actuator: the same chamber, cast more or fewer
    times (`mechanics.chambers`; every other parameter as the profile has it). The result
    keeps the profile's name and sha256, which recordings name beside their parameters.
    A profile stating its one built unit cannot change it (`InvalidInput`)."""
    if profile.unit is not None and len(profile.unit.chambers) != n_chambers:
        raise InvalidInput(
            "--rig chambers",
            f"profile {profile.name!r} states its built {len(profile.unit.chambers)}-chamber "
            f"unit; chambers={n_chambers} needs a profile without a unit",
        )
    mechanics = dataclasses.replace(profile.params.mechanics, chambers=n_chambers)
    params = dataclasses.replace(profile.params, mechanics=mechanics)
    return dataclasses.replace(profile, params=params)


def load_profile(name_or_path: str | Path) -> RigProfile:
    """A built-in profile by name, else a profile YAML file; validated (module docstring)."""
    spec = str(name_or_path)
    if spec in builtin_profiles():
        res = resources.files("punctures.recorder") / "builtin" / "profiles" / f"{spec}.yaml"
        return parse_profile(res.read_bytes(), f"built-in profile {spec}")
    path = Path(spec)
    if not path.exists():
        raise InvalidInput(
            "profile",
            f"{spec!r} is neither a built-in profile ({', '.join(builtin_profiles())}) "
            "nor an existing YAML file",
        )
    try:
        size = path.stat().st_size
        if size > MAX_PROFILE_BYTES:
            raise InvalidInput(
                str(path),
                f"{size} bytes is too large for a rig profile (at most {MAX_PROFILE_BYTES})",
            )
        data = path.read_bytes()
    except IsADirectoryError:
        raise InvalidInput(str(path), "is a folder; give a profile YAML file") from None
    except OSError as err:
        raise InvalidInput(str(path), f"cannot read: {err.strerror}") from None
    return parse_profile(data, str(path))


def parse_profile(data: bytes, where: str) -> RigProfile:
    """A profile from a file's bytes; `where` names the file in every error."""
    if len(data) > MAX_PROFILE_BYTES:
        raise InvalidInput(
            where, f"too large for a rig profile (at most {MAX_PROFILE_BYTES} bytes)"
        )
    doc = parse_yaml(data, where)
    try:
        return _profile(doc, hashlib.sha256(data).hexdigest(), where)
    except InvalidInput as err:
        if err.field.startswith(where):
            raise
        raise InvalidInput(f"{where}: {err.field}", err.message) from None


def _profile(doc: Any, sha256: str, where: str) -> RigProfile:
    if not isinstance(doc, dict):
        raise InvalidInput("profile", f"expected a mapping starting with 'format: {FORMAT}'")
    for key in doc:
        if key not in _KEYS:
            raise InvalidInput(str(key), f"unknown field; known fields: {', '.join(_KEYS)}")
    if doc.get("format") != FORMAT:
        raise InvalidInput("format", f"{doc.get('format')!r} is not {FORMAT!r}: not a rig profile")
    if type(doc.get("version")) is not int or doc["version"] != VERSION:
        raise InvalidInput(
            "version",
            f"{doc.get('version')!r} is not a profile version this toolkit reads ({VERSION}); "
            "upgrade the toolkit or rewrite the profile",
        )
    params = SimParams.from_dict(doc.get("params") or {}, "params")
    unit = (
        None
        if doc.get("unit") is None
        else RigUnitSpec.from_dict(doc["unit"], "unit", params.mechanics.chambers)
    )
    prov = doc.get("provenance")
    provenance = None if prov is None else from_mapping(Provenance, prov, "provenance")
    return RigProfile(
        name=doc.get("name", ""),
        description=doc.get("description") or "",
        params=params,
        unit=unit,
        provenance=provenance,
        sha256=sha256,
        source=where,
    )


def profile_text(profile: RigProfile) -> str:
    """The file a profile is saved as (a header, then its YAML form)."""
    return (
        "# A rig profile for the simulated rig (docs/simulator.md, 'Rig profiles').\n"
        "# Use it with --rig sim:profile=FILE.\n" + dump_yaml(profile.to_dict())
    )


def save_profile(profile: RigProfile, path: str | Path, *, overwrite: bool = False) -> RigProfile:
    """Write `profile` to `path` atomically (readers see no half-written file); an existing
    file is kept unless `overwrite`. Returns the profile as loaded back (with its sha256)."""
    path = Path(path)
    data = profile_text(profile).encode("utf-8")
    saved = parse_profile(data, str(path))  # what load_profile will read, checked first
    if path.exists() and not overwrite:
        raise InvalidInput(str(path), "already exists; choose another file or allow overwriting")
    if path.is_dir():
        raise InvalidInput(str(path), "is a folder; give a file name for the profile")
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        if overwrite:
            os.replace(tmp, path)
        else:
            os.link(tmp, path)  # fails if the file appeared meanwhile: never replaced
    except FileExistsError:
        raise InvalidInput(
            str(path), "already exists; choose another file or allow overwriting"
        ) from None
    except OSError as err:
        raise InvalidInput(str(path), f"cannot write the profile: {err.strerror}") from None
    finally:
        tmp.unlink(missing_ok=True)
    return saved


def profile_sha256(path: str | Path) -> str:
    """The sha256 of a profile file's bytes: the profile's identity."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _is_hex(text: str) -> bool:
    try:
        int(text, 16)
    except ValueError:
        return False
    return True
