"""Opening a rig from the command line's `--rig` value: the one way every command
(`record`, `diagnose`, `recover`, `rig ...`) gets its rig.

    sim                          the simulated rig, built-in profile `uncalibrated`
    sim:profile=NAME|FILE        the simulated rig on a rig profile (docs/simulator.md)
    sim:profile=NAME,chambers=N  that profile's actuator with N chambers (sim:chambers=N:
                                 the built-in profile's)
    serial:PORT[?options]        the Arduino rig
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from punctures.errors import InvalidInput
from punctures.recorder.rig import Rig, RigDescription

if TYPE_CHECKING:
    from punctures.recorder.sim.profiles import RigProfile

# Episodes the simulated rig integrates together for a campaign, and in real time, where
# the first episode must not wait for 256 others.
CAMPAIGN_BATCH = 256
REALTIME_BATCH = 4
SIM = "sim"
PROFILE_OPTION = "profile="
CHAMBERS_OPTION = "chambers="
RIG_HELP = (
    "'sim', 'sim:profile=NAME|FILE' (a rig profile), 'sim:profile=NAME,chambers=N' "
    "(that profile's actuator with N chambers) or 'serial:PORT'."
)


@dataclass(frozen=True)
class SimSpec:
    """A simulated-rig spec taken apart: the profile it names and, when it overrides the
    profile's chamber count (`chambers=N`), that count."""

    profile: str
    chambers: int | None = None

    @property
    def identity_rig(self) -> str:
        """The rig a campaign's identity names beside the profile: `sim`, or
        `sim:chambers=N` when the spec changes the profile's actuator."""
        return SIM if self.chambers is None else f"{SIM}:{CHAMBERS_OPTION}{self.chambers}"


def sim_spec(spec: str) -> SimSpec | None:
    """`sim`, `sim:profile=P`, `sim:chambers=N`, `sim:profile=P,chambers=N` taken apart
    (None when `spec` is not a simulated rig); a bad option is refused."""
    from punctures.recorder.sim.profiles import DEFAULT_PROFILE

    if spec == SIM:
        return SimSpec(DEFAULT_PROFILE)
    if not spec.startswith(SIM + ":"):
        return None
    profile, chambers = DEFAULT_PROFILE, None
    seen: set[str] = set()
    for option in spec[len(SIM) + 1 :].split(","):
        key = option.partition("=")[0]
        if key in seen:
            raise InvalidInput("--rig", f"{spec!r}: {key} is given twice")
        seen.add(key)
        if option.startswith(PROFILE_OPTION) and len(option) > len(PROFILE_OPTION):
            profile = option[len(PROFILE_OPTION) :]
        elif option.startswith(CHAMBERS_OPTION):
            chambers = _chambers(spec, option[len(CHAMBERS_OPTION) :])
        else:
            raise InvalidInput(
                "--rig",
                f"{spec!r}: the simulated rig takes profile=NAME|FILE and chambers=N "
                "(comma-separated), for example sim:profile=paper-calibrated,chambers=9",
            )
    return SimSpec(profile, chambers)


def _chambers(spec: str, value: str) -> int:
    """The `chambers=N` of a spec, in the physical range of `mechanics.chambers`."""
    from punctures.recorder.sim.params import MechanicalParams, physical_range

    rng = physical_range(MechanicalParams, "chambers")
    if not value.isdigit() or not rng.low <= int(value) <= rng.high:
        raise InvalidInput(
            "--rig chambers",
            f"{spec!r}: {value!r} is not a chamber count from {rng.low:g} to {rng.high:g}",
        )
    return int(value)


def sim_profile_name(spec: str) -> str | None:
    """The profile a simulated-rig spec names (the default one for plain `sim`), or None
    when `spec` is not a simulated rig."""
    parsed = sim_spec(spec)
    return None if parsed is None else parsed.profile


def rig_profile(spec: str) -> RigProfile | None:
    """The rig profile of a simulated-rig spec, loaded and checked, with the spec's
    chamber count when it gives one; None for other rigs."""
    parsed = sim_spec(spec)
    if parsed is None:
        return None
    from punctures.recorder.sim.profiles import load_profile, with_chambers

    profile = load_profile(parsed.profile)
    return profile if parsed.chambers is None else with_chambers(profile, parsed.chambers)


def rig_chambers(spec: str, device: Rig | None = None) -> int:
    """The chamber count of the rig `spec` names: the simulated rig's from its profile
    (and `chambers=N`), without opening it; any other from the opened `device`."""
    profile = rig_profile(spec)
    if profile is not None:
        return profile.params.mechanics.chambers
    if device is None:
        raise ValueError(f"{spec!r}: open the rig to learn its chamber count")
    return device.describe().n_chambers


def campaign_rig(spec: str, description: RigDescription | None = None) -> str:
    """The rig as a campaign's identity names it (`campaign_dir.Identity.rig`).

    The simulated rig: its spec (the identity adds the profile's name and sha256, the
    seed is the campaign's). A serial rig (`description`: what the opened device
    reported): its board id and firmware version and the settings that shape the data
    (IMU rate, ranges, filter; pressure and force rates), never the port, so the board
    comes back on another port as the same rig, and a heartbeat timeout or handshake time
    given to a resumed campaign changes nothing about it."""
    if sim_profile_name(spec) is not None or description is None or description.kind != "serial":
        return spec
    imu = description.imu
    board = description.parameters.get("board_id", "")
    shape = (
        f"rate_hz={imu.rate_hz:g}&accel_g={imu.accel_full_scale_g}"
        f"&gyro_dps={imu.gyro_full_scale_dps}&dlpf_hz={imu.dlpf_hz}"
        f"&pressure_hz={description.pressure_rate_hz or 0:g}"
        f"&force_hz={description.force_rate_hz or 0:g}"
    )
    return f"serial:{board}@{description.version}?{shape}"


def is_simulated(spec: str) -> bool:
    """Whether `spec` names the simulated rig (checked: a bad `sim:` option is refused)."""
    return sim_profile_name(spec) is not None


def open_rig(
    spec: str,
    *,
    seed: int = 0,
    first_episode: int = 0,
    last_end_ns: int | None = None,
    realtime: bool = False,
) -> Rig:
    """`sim[:profile=...]` opens the simulated rig with `seed`; `serial:PORT` the Arduino.

    The simulated rig starts at the campaign's episode `first_episode`, with its clock
    where the last complete episode left it (`last_end_ns`), so a resumed campaign
    records the same episodes, bit for bit, as an unbroken one.

    A serial spec may carry options: `serial:/dev/ttyACM0?rate_hz=500&accel_g=4`
    (see `punctures.recorder.serial.settings.SerialSettings`).
    """
    profile = rig_profile(spec)
    if profile is not None:
        from punctures.recorder.sim import SimulatedRig

        clock = (
            0 if last_end_ns is None else last_end_ns + round(profile.params.inter_episode_s * 1e9)
        )
        return SimulatedRig(
            seed=seed,
            profile=profile,
            first_episode=first_episode,
            clock_ns=clock,
            batch_size=REALTIME_BATCH if realtime else CAMPAIGN_BATCH,
        )
    if spec.startswith("serial:") and len(spec) > len("serial:"):
        from punctures.recorder.serial.rig import SerialRig
        from punctures.recorder.serial.settings import parse_spec

        return SerialRig(parse_spec(spec), seed=seed)
    raise InvalidInput(
        "--rig",
        f"{spec!r} is not 'sim', 'sim:profile=NAME|FILE[,chambers=N]' or 'serial:PORT' "
        "(for example serial:/dev/ttyACM0)",
    )
