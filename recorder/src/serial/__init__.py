"""The serial rig: an Arduino Mega 2560 running `recorder/src/firmware`, over USB serial.

`codec` holds the wire protocol (docs/serial-protocol.md), `settings` how a rig is
opened (`serial:PORT?...`), `clock` the device-to-host time mapping. The host side is in
two layers: the transport, `link` (the port, the reader and heartbeat threads, commands
retried under their seq, clock sync) filing what arrives in an `inbox`; and on top of it
`rig`, the `SerialRig` (settings, episodes, conditions), which cuts each episode's
window and judges its link quality with `episode`. `emulator` runs the firmware's host
build on a pseudo-terminal fed by the simulator (`world`; `punctures rig emulate`).
"""
