// Host-side declaration of the Watchdog_t4 API the sketch uses (see Arduino.h here).
#pragma once
struct WDT_timings_t { double timeout; };
enum { WDT1, WDT2, WDT3 };
template <int N> class WDT_T4 {
public:
    void begin(WDT_timings_t t);
    void feed();
};
