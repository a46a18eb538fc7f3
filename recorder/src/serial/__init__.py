"""The serial rig: an Arduino Mega 2560 running `recorder/src/firmware`, over USB serial.

`codec` holds the wire protocol (docs/serial-protocol.md), `settings` how a rig is
opened (`serial:PORT?...`), `clock` the device-to-host time mapping. The host side is in
two layers: the transport, `link` (the port, the reader and heartbeat threads, commands
retried under their seq, clock sync) filing what arrives in an `inbox`; and on top of it
`rig`, the `SerialRig` (settings, episodes, conditions), which cuts each episode's
window and judges its link quality with `episode`. `emulator` runs the firmware's host
build on a pseudo-terminal fed by the simulator (`world`; `punctures rig emulate`).

`SerialRig` implements the rig interface (`punctures.recorder.Rig`), opened from a
`SerialSettings` (`parse_spec`) over a `SerialLink`; `RigLost` is the error when the
device stops answering; `Emulator` is the host build as a rig's other end.

Every name loads its module on first use (`punctures.lazy`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from punctures.lazy import lazy_exports

__all__ = ["Emulator", "RigLost", "SerialLink", "SerialRig", "SerialSettings", "parse_spec"]

if TYPE_CHECKING:
    from punctures.recorder.serial.emulator import Emulator
    from punctures.recorder.serial.link import RigLost, SerialLink
    from punctures.recorder.serial.rig import SerialRig
    from punctures.recorder.serial.settings import SerialSettings, parse_spec
else:
    __getattr__, __dir__ = lazy_exports(
        __name__,
        {
            "emulator": ["Emulator"],
            "link": ["RigLost", "SerialLink"],
            "rig": ["SerialRig"],
            "settings": ["SerialSettings", "parse_spec"],
        },
    )
