// furuta-gym reference firmware for a Teensy 4.1 (see firmware/README.md).
// The sketch is thin: the protocol, state machine, watchdog and limits are the portable C core
// (fr_core.c), the loop is fr_app.c, the hardware is board_teensy41.cpp.
#include <Watchdog_t4.h>

#include "board_config.h"
#include "fr_app.h"
#include "fr_mlp.h"

static fr_app app;
static WDT_T4<WDT3> mcu_watchdog;

void setup()
{
    const fr_config cfg = {CFG_THETA_CPR,     CFG_ALPHA_CPR,     CFG_CMD_LIMIT_MV,    CFG_ARM_LIMIT_COUNTS,
                           CFG_WATCHDOG_MS,   CFG_TICK_US,       CFG_BRAKE_MV,        CFG_BRAKE_DECEL,
                           CFG_BRAKE_LIN_CPS, CFG_STOP_CPS,      CFG_STOP_TIMEOUT_MS, CFG_OVERSPEED_CPS,
                           CFG_ALPHA_MAX_CPS, CFG_ENC_CHECK_MV,  CFG_ENC_FROZEN_MS,   CFG_PROBE_MV,
                           CFG_PROBE_COUNTS,  CFG_PROBE_MS};
    fr_app_init(&app, &cfg); // output 0, amplifier disabled; a bad cfg leaves the core faulted
    fr_set_loader(&app.core, fr_mlp_loader(CTRL_BUFFER_BYTES, CTRL_PERIOD_US, board_micros)); // on-board control
    WDT_timings_t wd;
    wd.timeout = MCU_WATCHDOG_MS; // RTWDOG: milliseconds
    mcu_watchdog.begin(wd);
}

void loop()
{
    if (fr_app_poll(&app)) {
        mcu_watchdog.feed();
        // LED: on while enabled or stopping, blinking at 4 Hz while faulted, off while disabled
        uint8_t mode = fr_mode(&app.core);
        bool led = mode == FR_MODE_ENABLED || mode == FR_MODE_STOPPING || (mode == FR_MODE_FAULT && millis() % 250 < 125);
        digitalWriteFast(PIN_LED, led ? HIGH : LOW);
    }
}
