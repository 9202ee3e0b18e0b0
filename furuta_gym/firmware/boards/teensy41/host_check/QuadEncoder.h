// Host-side declaration of the QuadEncoder API the board layer uses (see Arduino.h here).
#pragma once
#include <stdint.h>
class QuadEncoder {
public:
    QuadEncoder(uint8_t channel, uint8_t phase_a_pin, uint8_t phase_b_pin, uint8_t pullups);
    struct { bool enableReverseDirection; } EncConfig;
    void setInitConfig();
    void init();
    int32_t getPosition();
};
