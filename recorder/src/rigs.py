"""Opening a rig from the command line's `--rig` value (`sim` or `serial:PORT`): the one
way every command (`record`, `diagnose`, `recover`, `rig ...`) gets its rig."""

from __future__ import annotations

from punctures.errors import InvalidInput
from punctures.recorder.rig import Rig

# Episodes the simulated rig integrates together for a campaign, and in real time, where
# the first episode must not wait for 256 others.
CAMPAIGN_BATCH = 256
REALTIME_BATCH = 4


def open_rig(
    spec: str,
    *,
    seed: int = 0,
    first_episode: int = 0,
    last_end_ns: int | None = None,
    realtime: bool = False,
) -> Rig:
    """`sim` opens the simulated rig with `seed`; `serial:PORT` the Arduino rig.

    The simulated rig starts at the campaign's episode `first_episode`, with its clock
    where the last complete episode left it (`last_end_ns`), so a resumed campaign
    records the same episodes, bit for bit, as an unbroken one.

    A serial spec may carry options: `serial:/dev/ttyACM0?rate_hz=500&accel_g=4`
    (see `punctures.recorder.serial.settings.SerialSettings`).
    """
    if spec == "sim":
        from punctures.recorder.sim import SimParams, SimulatedRig

        clock = 0 if last_end_ns is None else last_end_ns + round(SimParams().inter_episode_s * 1e9)
        return SimulatedRig(
            seed=seed,
            first_episode=first_episode,
            clock_ns=clock,
            batch_size=REALTIME_BATCH if realtime else CAMPAIGN_BATCH,
        )
    if spec.startswith("serial:") and len(spec) > len("serial:"):
        from punctures.recorder.serial.rig import SerialRig
        from punctures.recorder.serial.settings import parse_spec

        return SerialRig(parse_spec(spec), seed=seed)
    raise InvalidInput(
        "--rig", f"{spec!r} is not 'sim' or 'serial:PORT' (for example serial:/dev/ttyACM0)"
    )
