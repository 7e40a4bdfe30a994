/* The sensors' and drives' frames (fwfr_drives.h). */
#include "fwfr_drives.h"

int fwfr_as5047_angle(uint16_t frame, uint16_t *angle)
{
    unsigned ones = 0;
    uint16_t bits = frame;
    while (bits) {
        ones += bits & 1u;
        bits = (uint16_t)(bits >> 1);
    }
    if (ones & 1u)
        return FWFR_AS5047_PARITY;
    if (frame & 0x4000u)
        return FWFR_AS5047_ERROR_FLAG;
    *angle = (uint16_t)(frame & 0x3FFFu);
    return FWFR_AS5047_OK;
}

static int32_t bounded(int32_t value, int32_t limit)
{
    if (value > limit)
        return limit;
    if (value < -limit)
        return -limit;
    return value;
}

uint32_t fwfr_escon_compare(int16_t torque, int16_t full_scale, uint32_t period_ticks)
{
    /* duty = 50 % + 40 % * torque / full_scale, in ticks, rounded to the nearest */
    int32_t scale = full_scale > 0 ? full_scale : 1;
    int32_t t = bounded(torque, scale);
    int64_t half = (int64_t)period_ticks / 2;
    int64_t swing = ((int64_t)period_ticks * 4 * t + (t >= 0 ? 5 : -5) * (int64_t)scale)
                    / (10 * (int64_t)scale);
    return (uint32_t)(half + swing);
}

size_t fwfr_jrk_command(int16_t torque, int16_t full_scale, int enabled, uint8_t out[2])
{
    int32_t scale = full_scale > 0 ? full_scale : 1;
    int32_t t = bounded(torque, scale);
    int32_t target;
    if (!enabled) {
        out[0] = FWFR_JRK_STOP;
        return 1;
    }
    target = 2048 + (FWFR_JRK_SPAN * t + (t >= 0 ? scale / 2 : -scale / 2)) / scale;
    out[0] = (uint8_t)(0xC0u + ((uint32_t)target & 0x1Fu));   /* "set target", low 5 bits */
    out[1] = (uint8_t)(((uint32_t)target >> 5) & 0x7Fu);      /* the high 7 bits */
    return 2;
}
