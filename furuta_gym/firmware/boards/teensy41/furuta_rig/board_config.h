/* Teensy 4.1 reference board: pins and rig constants (see firmware/README.md for the wiring). */
#ifndef FR_BOARD_CONFIG_H
#define FR_BOARD_CONFIG_H

/* Encoders: hardware quadrature decoders (ENC1, ENC2) through the XBAR, QuadEncoder library. */
#define PIN_THETA_A 0
#define PIN_THETA_B 1
#define PIN_ALPHA_A 2
#define PIN_ALPHA_B 3
#define THETA_REVERSE 0 /* 1 if theta counts down with the arm turning counter-clockwise seen from above */
#define ALPHA_REVERSE 0 /* 1 if alpha counts down in the package's positive-alpha direction */

/* Amplifier command: 12-bit PWM -> 2nd-order RC filter -> differential stage -> +-10 V reference input. */
#define PIN_CMD_PWM 9
#define PWM_BITS 12
#define PWM_HZ 36621.09f     /* the ideal 12-bit frequency at 600 MHz (PJRC) */
#define CMD_FULL_SCALE_MV 10000 /* the stage's output at duty 0 / 100 %: -FULL / +FULL */

/* Amplifier enable (inhibit) line: high = enabled; 10 k pull-down so reset/boot leaves it disabled. */
#define PIN_AMP_ENABLE 10
#define PIN_LED 13

/* The firmware configuration (fr_config, reported in HELLO_REPLY). `furuta-gym firmware sketch` rewrites
 * these lines from FirmwareConfig.from_params(rig params); the values here are the seed rig's defaults
 * (tests/test_firmware.py checks that they equal FirmwareConfig()). */
#define CFG_THETA_CPR 4096u
#define CFG_ALPHA_CPR 4096u
#define CFG_CMD_LIMIT_MV 10000
#define CFG_ARM_LIMIT_COUNTS 2560
#define CFG_WATCHDOG_MS 50u
#define CFG_TICK_US 1000u
/* The quick stop, the speed limits, the encoder checks and the polarity check (fr_config, fr_core.h). */
#define CFG_BRAKE_MV 10000
#define CFG_BRAKE_DECEL 5585
#define CFG_BRAKE_LIN_CPS 1304
#define CFG_STOP_CPS 326
#define CFG_STOP_TIMEOUT_MS 3802u
#define CFG_OVERSPEED_CPS 13038
#define CFG_ALPHA_MAX_CPS 65190
#define CFG_ENC_CHECK_MV 3000
#define CFG_ENC_FROZEN_MS 100u
#define CFG_PROBE_MV 2500
#define CFG_PROBE_COUNTS 17u
#define CFG_PROBE_MS 300u

/* MCU watchdog (RTWDOG, WDT3): resets the board, and so drops the enable line, if loop() hangs. */
#define MCU_WATCHDOG_MS 100

/* On-board control: the controller a host loads over the wire (CTRL_LOAD_*, controller/fr_mlp.c) runs at
 * this period [us] from a buffer of this size [bytes] (fr_mlp.c's static buffer, FR_MLP_BUFFER_BYTES, is
 * the most it can be). */
#define CTRL_PERIOD_US 10000u
#define CTRL_BUFFER_BYTES (128u * 1024u)

#endif
