// Host-side declarations of the Teensyduino calls the sketch uses, for a syntax/type check with c++
// (tests/test_firmware.py). Not an emulator: nothing here runs.
#pragma once
#include <stddef.h>
#include <stdint.h>
#define HIGH 1
#define LOW 0
#define OUTPUT 1
void pinMode(uint8_t pin, uint8_t mode);
void digitalWriteFast(uint8_t pin, uint8_t value);
void analogWriteResolution(unsigned bits);
void analogWriteFrequency(uint8_t pin, float hz);
void analogWrite(uint8_t pin, int value);
uint32_t micros(void);
uint32_t millis(void);
struct usb_serial_class {
    void begin(long baud);
    int available();
    size_t readBytes(char *buf, size_t n);
    int availableForWrite();
    size_t write(const uint8_t *buf, size_t n);
};
extern usb_serial_class Serial;
