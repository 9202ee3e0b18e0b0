// Teensy 4.1 implementation of the board layer (fr_board.h). Needs Teensyduino and the QuadEncoder
// library (https://github.com/mjs513/Teensy-4.x-Quad-Encoder-Library).
#include <Arduino.h>
#include <QuadEncoder.h>

#include "board_config.h"
#include "fr_board.h"

static QuadEncoder enc_theta(1, PIN_THETA_A, PIN_THETA_B, 0);
static QuadEncoder enc_alpha(2, PIN_ALPHA_A, PIN_ALPHA_B, 0);

static const int PWM_MAX = (1 << PWM_BITS) - 1;

void board_init(void)
{
    pinMode(PIN_AMP_ENABLE, OUTPUT); // first: the amplifier stays inhibited
    digitalWriteFast(PIN_AMP_ENABLE, LOW);
    pinMode(PIN_LED, OUTPUT);
    digitalWriteFast(PIN_LED, LOW);
    analogWriteResolution(PWM_BITS);
    analogWriteFrequency(PIN_CMD_PWM, PWM_HZ);
    board_write_output(0, false);
    enc_theta.setInitConfig();
    enc_theta.EncConfig.enableReverseDirection = THETA_REVERSE;
    enc_theta.init();
    enc_alpha.setInitConfig();
    enc_alpha.EncConfig.enableReverseDirection = ALPHA_REVERSE;
    enc_alpha.init();
    Serial.begin(115200); // USB CDC: the baud rate is ignored
}

uint32_t board_micros(void) { return micros(); }

int32_t board_theta_count(void) { return (int32_t)enc_theta.getPosition(); }
int32_t board_alpha_count(void) { return (int32_t)enc_alpha.getPosition(); }

void board_write_output(int16_t mV, bool enable)
{
    if (!enable)
        mV = 0;
    int32_t v = mV;
    if (v > CMD_FULL_SCALE_MV)
        v = CMD_FULL_SCALE_MV;
    if (v < -CMD_FULL_SCALE_MV)
        v = -CMD_FULL_SCALE_MV;
    // duty 0 -> -FULL, PWM_MAX -> +FULL, mid-scale -> 0 V (rounded to the nearest level)
    int32_t duty = ((v + CMD_FULL_SCALE_MV) * PWM_MAX + CMD_FULL_SCALE_MV) / (2 * CMD_FULL_SCALE_MV);
    analogWrite(PIN_CMD_PWM, duty);
    digitalWriteFast(PIN_AMP_ENABLE, enable ? HIGH : LOW);
}

size_t board_serial_read(uint8_t *buf, size_t cap)
{
    int n = Serial.available();
    if (n <= 0)
        return 0;
    if ((size_t)n > cap)
        n = (int)cap;
    return Serial.readBytes((char *)buf, (size_t)n); // returns at once: n bytes are waiting
}

size_t board_serial_write(const uint8_t *buf, size_t n)
{
    int room = Serial.availableForWrite();
    if (room <= 0)
        return 0;
    if ((size_t)room < n)
        n = (size_t)room;
    return Serial.write(buf, n);
}
