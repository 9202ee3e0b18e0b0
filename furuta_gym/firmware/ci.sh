#!/usr/bin/env bash
# The firmware's CI: strict host build and unit tests, the same under ASan and UBSan, a bounded fuzz run,
# the Cortex-M7 cross build (Teensy 4.1) with its flash and RAM, and the unit tests and the fuzz harness
# on an ARM instruction set under qemu-arm.
#
#   furuta_gym/firmware/ci.sh [all|host|sanitize|fuzz|m7|qemu]...     (default: all)
#
# Needs cc for host, sanitize and fuzz; arm-none-eabi-gcc for m7; arm-linux-gnueabihf-gcc and qemu-arm
# for qemu (Debian: apt-get install -y gcc-arm-none-eabi qemu-user gcc-arm-linux-gnueabihf). A step
# whose tools are missing prints "SKIP: ..." and the script exits 77 at the end (no step failed).
# FUZZ_EVENTS (default 2000000) sets the fuzz run's length.
set -euo pipefail
cd "$(dirname "$0")"

WARN=(-std=c11 -Wall -Wextra -Wpedantic -Wconversion -Wshadow -Wstrict-prototypes -Wmissing-prototypes -Werror)
INC=(-Icore -Iboards/host_stub -Itests -Icontroller)
CORE=(core/fr_frame.c core/fr_core.c)
# the loader of controllers sent over the wire (fr_mlp.c) and the runtime it evaluates them with (fr_ctrl.c)
LOADER=(controller/fr_mlp.c controller/fr_ctrl.c)
TEST_SRC=("${CORE[@]}" "${LOADER[@]}" core/fr_app.c boards/host_stub/board_stub.c tests/test_core.c)
LM=(-ffp-contract=off -lm)
FUZZ_SRC=("${CORE[@]}" tests/fuzz_core.c)
M7=(-mcpu=cortex-m7 -mfpu=fpv5-d16 -mfloat-abi=hard -mthumb)
CC=${CC:-cc}
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
skipped=0

have() { command -v "$1" >/dev/null 2>&1; }
skip() { echo "SKIP: $*"; skipped=1; }

step_host() {
    echo "== host: $CC ${WARN[*]} -O2, C unit tests"
    "$CC" "${WARN[@]}" -O2 "${INC[@]}" "${TEST_SRC[@]}" "${LM[@]}" -o "$OUT/test_core"
    "$OUT/test_core"
}

step_sanitize() {
    echo "== sanitize: -fsanitize=address,undefined, C unit tests"
    "$CC" "${WARN[@]}" -O1 -g -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer \
        "${INC[@]}" "${TEST_SRC[@]}" "${LM[@]}" -o "$OUT/test_core_san"
    "$OUT/test_core_san"
}

step_fuzz() {
    echo "== fuzz: ${FUZZ_EVENTS:-2000000} events (CRC-32C), then the power check (an 8-bit check)"
    "$CC" "${WARN[@]}" -O2 -DFR_FUZZ_HOOK "${INC[@]}" "${FUZZ_SRC[@]}" -o "$OUT/fuzz"
    "$OUT/fuzz" "${FUZZ_EVENTS:-2000000}" 1
    "$CC" "${WARN[@]}" -O2 -DFR_FUZZ_HOOK -DFR_CRC_CHECK_MASK=0xFFu "${INC[@]}" "${FUZZ_SRC[@]}" -o "$OUT/fuzz8"
    if "$OUT/fuzz8" "${FUZZ_EVENTS:-2000000}" 1; then
        echo "FAIL: the fuzz harness found no unintended frame with an 8-bit check: it has no power"
        return 1
    fi
}

step_m7() {
    if ! have arm-none-eabi-gcc; then skip "m7: arm-none-eabi-gcc not found (apt-get install gcc-arm-none-eabi)"; return; fi
    echo "== m7: arm-none-eabi-gcc ${M7[*]} -Os -Werror: the core, the board layer's portable part (fr_app.c) and the controller loader (fr_mlp.c, fr_ctrl.c)"
    local objs=()
    for src in "${CORE[@]}" core/fr_app.c "${LOADER[@]}"; do
        local obj="$OUT/$(basename "${src%.c}").o"
        arm-none-eabi-gcc "${WARN[@]}" "${M7[@]}" -Os -ffp-contract=off -ffunction-sections -fdata-sections -Icore \
            -Icontroller -c "$src" -o "$obj"
        objs+=("$obj")
    done
    arm-none-eabi-size "${objs[@]}"
    # A linked image: the portable loop over the host-stub board (plain C), newlib-nano, no OS.
    printf '%s\n' '#include "fr_app.h"' '#include "fr_mlp.h"' 'static fr_app app;' \
        'static const fr_config CFG = {4096u, 4096u, 10000, 2560, 50u, 1000u, 10000, 5585, 1304, 326,' \
        '                              3802u, 13038, 65190, 3000, 100u, 2500, 17u, 300u};' \
        'int main(void) { fr_app_init(&app, &CFG); fr_set_loader(&app.core, fr_mlp_loader(131072u, 10000u, board_micros));' \
        '                 for (;;) fr_app_poll(&app); }' > "$OUT/m7_main.c"
    arm-none-eabi-gcc "${WARN[@]}" "${M7[@]}" -Os -ffp-contract=off -ffunction-sections -fdata-sections \
        -Wl,--gc-sections --specs=nano.specs --specs=nosys.specs -Icore -Iboards/host_stub -Icontroller \
        "${CORE[@]}" core/fr_app.c "${LOADER[@]}" boards/host_stub/board_stub.c \
        "$OUT/m7_main.c" -lm -o "$OUT/furuta_m7.elf"
    arm-none-eabi-size "$OUT/furuta_m7.elf"
    echo "(text = flash; data + bss = RAM, of which the host-stub board's test queues STUB and the loop's state app:)"
    arm-none-eabi-nm -S --size-sort "$OUT/furuta_m7.elf" | grep -E " (app|STUB|mlp_buffer)$"
}

step_qemu() {
    if ! have arm-linux-gnueabihf-gcc || ! have qemu-arm; then
        skip "qemu: arm-linux-gnueabihf-gcc or qemu-arm not found (apt-get install gcc-arm-linux-gnueabihf qemu-user)"
        return
    fi
    echo "== qemu: arm-linux-gnueabihf-gcc -static (ARMv7, hard float), C unit tests and fuzz under qemu-arm"
    arm-linux-gnueabihf-gcc "${WARN[@]}" -O2 -static "${INC[@]}" "${TEST_SRC[@]}" "${LM[@]}" -o "$OUT/test_core_arm"
    qemu-arm "$OUT/test_core_arm"
    arm-linux-gnueabihf-gcc "${WARN[@]}" -O2 -static -DFR_FUZZ_HOOK "${INC[@]}" "${FUZZ_SRC[@]}" -o "$OUT/fuzz_arm"
    qemu-arm "$OUT/fuzz_arm" 200000 1
}

steps=("$@")
[ ${#steps[@]} -eq 0 ] && steps=(all)
for s in "${steps[@]}"; do
    case "$s" in
    all) step_host; step_sanitize; step_fuzz; step_m7; step_qemu ;;
    host | sanitize | fuzz | m7 | qemu) "step_$s" ;;
    *) echo "unknown step $s (all, host, sanitize, fuzz, m7, qemu)"; exit 2 ;;
    esac
done
[ "$skipped" -eq 0 ] || exit 77
echo "== firmware CI passed"
