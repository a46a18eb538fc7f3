#include "safety.h"

void safety_init(safety *s)
{
    s->heartbeat_timeout_us = (uint32_t)FW_DEFAULT_HEARTBEAT_MS * 1000UL;
    s->max_inflate_us = (uint32_t)FW_DEFAULT_MAX_INFLATE_MS * 1000UL;
    s->pressure_limit_counts = 0;
    s->last_heartbeat_us = 0;
    s->armed = 0;
    s->tripped = 0;
    for (uint8_t c = 0; c < N_CHAMBERS; c++) {
        s->inlet_open[c] = 0;
        s->inlet_since_us[c] = 0;
    }
}

void safety_heartbeat(safety *s, uint64_t now_us)
{
    s->last_heartbeat_us = now_us;
    s->armed = 1;
    s->tripped = 0;
}

void safety_valve_changed(safety *s, uint8_t valve, uint8_t open, uint64_t now_us)
{
    if (valve % 2u != VALVE_INLET) {
        return;
    }
    uint8_t c = valve / 2u;
    if (open && !s->inlet_open[c]) {
        s->inlet_since_us[c] = now_us;
    }
    s->inlet_open[c] = open ? 1u : 0u;
}

uint8_t safety_check(safety *s, uint64_t now_us, uint16_t (*pressure)(uint8_t), uint8_t *chamber)
{
    *chamber = 0;
    if (s->armed && !s->tripped && now_us - s->last_heartbeat_us > s->heartbeat_timeout_us) {
        s->tripped = 1;
        return FAULT_HEARTBEAT;
    }
    for (uint8_t c = 0; c < N_CHAMBERS; c++) {
        if (!s->inlet_open[c]) {
            continue;
        }
        if (now_us - s->inlet_since_us[c] > s->max_inflate_us) {
            *chamber = (uint8_t)(c + 1u);
            return FAULT_INFLATE_LIMIT;
        }
        if (s->pressure_limit_counts) {
            uint16_t p = pressure((uint8_t)(c + 1u));
            if (p != 0xFFFFu && p > s->pressure_limit_counts) {
                *chamber = (uint8_t)(c + 1u);
                return FAULT_PRESSURE_LIMIT;
            }
        }
    }
    return 0;
}
