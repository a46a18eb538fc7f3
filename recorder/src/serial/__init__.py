"""The serial rig: an Arduino Mega 2560 running `recorder/src/firmware`, over USB serial.

`SerialRig` implements the rig interface (`punctures.recorder.Rig`), opened from
`serial:PORT[?key=value&...]` (`SerialSettings`, `parse_spec`). `Emulator` runs the
firmware's host build on a pseudo-terminal fed by the simulator (`punctures rig
emulate`). Inside: `codec` holds the wire protocol (docs/serial-protocol.md), `clock`
the device-to-host time mapping, `world` the simulator as the firmware's physical world.

Every name loads its module on first use (`punctures.lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from punctures.lazy import lazy_exports

__all__ = ["Emulator", "SerialRig", "SerialSettings", "parse_spec"]

if TYPE_CHECKING:
    from punctures.recorder.serial.emulator import Emulator
    from punctures.recorder.serial.rig import SerialRig
    from punctures.recorder.serial.settings import SerialSettings, parse_spec
else:
    __getattr__, __dir__ = lazy_exports(
        __name__,
        {
            "emulator": ["Emulator"],
            "rig": ["SerialRig"],
            "settings": ["SerialSettings", "parse_spec"],
        },
    )
