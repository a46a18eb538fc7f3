#ifndef SOFTBOT_HAL_AVR_H
#define SOFTBOT_HAL_AVR_H
/* Pins, serial port and sensors of the Arduino Mega 2560 (wiring table in hal_avr.cpp). */
void hal_avr_begin(void);
#endif
