"""Opening a rig from the command line's `--rig` value (`sim` or `serial:PORT`)."""

from __future__ import annotations

from punctures.errors import InvalidInput
from punctures.recorder.rig import Rig
from punctures.recorder.sim import SimulatedRig


def open_rig(spec: str, *, seed: int = 0) -> Rig:
    """`sim` opens the simulated rig with `seed`; `serial:PORT` the Arduino rig.

    A serial spec may carry options: `serial:/dev/ttyACM0?rate_hz=500&accel_g=4`
    (see `punctures.recorder.serial.settings.SerialSettings`).
    """
    if spec == "sim":
        return SimulatedRig(seed=seed)
    if spec.startswith("serial:") and len(spec) > len("serial:"):
        from punctures.recorder.serial.rig import SerialRig
        from punctures.recorder.serial.settings import parse_spec

        return SerialRig(parse_spec(spec), seed=seed)
    raise InvalidInput(
        "--rig", f"{spec!r} is not 'sim' or 'serial:PORT' (for example serial:/dev/ttyACM0)"
    )
