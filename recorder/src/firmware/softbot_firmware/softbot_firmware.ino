// softbot-punctures firmware for the Arduino Mega 2560.
//
// The whole firmware is in src/: a portable core (framing, protocol, pulse scheduler,
// safety watchdog) and the board's hardware layer (src/hal_avr.cpp, with the wiring
// table). Protocol: docs/serial-protocol.md. Build and flash: `make firmware`, then
// `make -C recorder/src/firmware flash PORT=/dev/ttyACM0`.
#include "src/device.h"
#include "src/hal_avr.h"

void setup() {
  hal_avr_begin();
  device_init();
}

void loop() {
  device_poll();
}
