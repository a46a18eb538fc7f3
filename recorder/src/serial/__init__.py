"""The serial rig: an Arduino Mega 2560 running `recorder/src/firmware`, over USB serial.

`codec` holds the wire protocol (docs/serial-protocol.md), `clock` the device-to-host
time mapping, `rig` the `SerialRig`, `emulator` the firmware's host build on a
pseudo-terminal fed by the simulator (`punctures rig emulate`).
"""
