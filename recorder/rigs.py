"""Opening a rig from the command line's `--rig` value (`sim` or `serial:PORT`)."""

from __future__ import annotations

from punctures.errors import InvalidInput
from punctures.recorder.rig import Rig
from punctures.recorder.sim import SimulatedRig


def open_rig(spec: str, *, seed: int = 0) -> Rig:
    """`sim` opens the simulated rig with `seed`; `serial:PORT` the Arduino rig."""
    if spec == "sim":
        return SimulatedRig(seed=seed)
    if spec.startswith("serial:") and len(spec) > len("serial:"):
        raise InvalidInput("--rig", "the serial rig is not part of this version yet; use --rig sim")
    raise InvalidInput(
        "--rig", f"{spec!r} is not 'sim' or 'serial:PORT' (for example serial:/dev/ttyACM0)"
    )
