/* The codec of firmware/PROTOCOL.md: COBS, CRC-16/CCITT-FALSE, little-endian fields. */
#include "fwfr_protocol.h"

#include <string.h>

uint16_t fwfr_crc16(const uint8_t *data, size_t n)
{
    uint16_t crc = 0xFFFFu;
    size_t i;
    int bit;
    for (i = 0; i < n; ++i) {
        crc ^= (uint16_t)((uint16_t)data[i] << 8);
        for (bit = 0; bit < 8; ++bit)
            crc = (uint16_t)((crc & 0x8000u) ? ((unsigned)crc << 1) ^ 0x1021u : (unsigned)crc << 1);
    }
    return crc;
}

size_t fwfr_cobs_encode(const uint8_t *in, size_t n, uint8_t *out, size_t out_size)
{
    size_t code_at = 0, o = 1, i;
    uint8_t code = 1;
    if (out_size < 1)
        return 0;
    for (i = 0; i < n; ++i) {
        if (in[i] != 0) {
            if (o >= out_size)
                return 0;
            out[o++] = in[i];
            ++code;
        }
        if (in[i] == 0 || code == 0xFF) {
            out[code_at] = code;
            code = 1;
            code_at = o;
            /* a full block at the very end needs no code byte after it */
            if (in[i] != 0 && i + 1 == n)
                return o;
            if (o >= out_size)
                return 0;
            ++o;
        }
    }
    out[code_at] = code;
    return o;
}

size_t fwfr_cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t out_size)
{
    size_t i = 0, o = 0, k;
    while (i < n) {
        uint8_t code = in[i];
        if (code == 0 || i + code > n)
            return 0;
        for (k = 1; k < code; ++k) {
            if (in[i + k] == 0 || o >= out_size)
                return 0;
            out[o++] = in[i + k];
        }
        i += code;
        if (code != 0xFF && i < n) {
            if (o >= out_size)
                return 0;
            out[o++] = 0;
        }
    }
    return o;
}

static void put16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static void put32(uint8_t *p, uint32_t v) { put16(p, (uint16_t)v); put16(p + 2, (uint16_t)(v >> 16)); }
static uint16_t get16(const uint8_t *p) { return (uint16_t)(p[0] | (p[1] << 8)); }
static uint32_t get32(const uint8_t *p) { return (uint32_t)get16(p) | ((uint32_t)get16(p + 2) << 16); }

/* payload length of each type, type byte included; 0 = unknown type */
static size_t payload_length(uint8_t type)
{
    switch (type) {
    case FWFR_HELLO: return 4;
    case FWFR_HELLO_ACK: return 6;
    case FWFR_STATE: return 16;
    case FWFR_COMMAND: return 9;
    case FWFR_STATUS: return 14;
    default: return 0;
    }
}

size_t fwfr_encode(const fwfr_frame *f, uint8_t *out, size_t out_size)
{
    uint8_t p[FWFR_MAX_FRAME];
    size_t n = payload_length(f->type), w;
    uint16_t crc;
    if (n == 0)
        return 0;
    p[0] = f->type;
    switch (f->type) {
    case FWFR_HELLO:
        p[1] = f->u.hello.seq; p[2] = f->u.hello.version; p[3] = f->u.hello.answer_cycles;
        break;
    case FWFR_HELLO_ACK:
        p[1] = f->u.hello_ack.seq; p[2] = f->u.hello_ack.version;
        p[3] = f->u.hello_ack.accepted; put16(p + 4, f->u.hello_ack.period_us);
        break;
    case FWFR_STATE:
        p[1] = f->u.state.seq; put16(p + 2, f->u.state.sample); put32(p + 4, f->u.state.time_us);
        put16(p + 8, f->u.state.theta1); put16(p + 10, f->u.state.theta2);
        put16(p + 12, f->u.state.hip); p[14] = f->u.state.command_seq; p[15] = f->u.state.flags;
        break;
    case FWFR_COMMAND:
        p[1] = f->u.command.seq; put16(p + 2, f->u.command.sample); p[4] = f->u.command.enable;
        put16(p + 5, (uint16_t)f->u.command.knee); put16(p + 7, (uint16_t)f->u.command.hip);
        break;
    default: /* FWFR_STATUS */
        p[1] = f->u.status.seq; put16(p + 2, f->u.status.frames_ok);
        put16(p + 4, f->u.status.crc_errors); put16(p + 6, f->u.status.cobs_errors);
        put16(p + 8, f->u.status.other_errors); put16(p + 10, f->u.status.watchdog_trips);
        p[12] = f->u.status.version; p[13] = f->u.status.flags;
        break;
    }
    crc = fwfr_crc16(p, n);
    put16(p + n, crc);
    w = fwfr_cobs_encode(p, n + 2, out, out_size);
    if (w == 0 || w >= out_size)
        return 0;
    out[w] = 0;
    return w + 1;
}

enum fwfr_error fwfr_decode(const uint8_t *encoded, size_t n, fwfr_frame *f)
{
    uint8_t p[FWFR_MAX_FRAME];
    size_t length, want;
    if (n > FWFR_MAX_FRAME)
        return FWFR_COBS_ERROR;
    length = fwfr_cobs_decode(encoded, n, p, sizeof p);
    if (length == 0)
        return FWFR_COBS_ERROR;
    if (length < 3)
        return FWFR_LENGTH_ERROR;
    if (fwfr_crc16(p, length - 2) != get16(p + length - 2))
        return FWFR_CRC_ERROR;
    want = payload_length(p[0]);
    if (want == 0)
        return FWFR_UNKNOWN_FRAME;
    /* a version-1 HELLO (3 bytes) is taken too, so that its version can be refused */
    if (length - 2 != want && !(p[0] == FWFR_HELLO && length - 2 == 3))
        return FWFR_LENGTH_ERROR;
    memset(f, 0, sizeof *f);
    f->type = p[0];
    switch (p[0]) {
    case FWFR_HELLO:
        f->u.hello.seq = p[1]; f->u.hello.version = p[2];
        f->u.hello.answer_cycles = length - 2 == 4 ? p[3] : 0;
        break;
    case FWFR_HELLO_ACK:
        f->u.hello_ack.seq = p[1]; f->u.hello_ack.version = p[2];
        f->u.hello_ack.accepted = p[3]; f->u.hello_ack.period_us = get16(p + 4);
        break;
    case FWFR_STATE:
        f->u.state.seq = p[1]; f->u.state.sample = get16(p + 2); f->u.state.time_us = get32(p + 4);
        f->u.state.theta1 = get16(p + 8); f->u.state.theta2 = get16(p + 10);
        f->u.state.hip = get16(p + 12); f->u.state.command_seq = p[14]; f->u.state.flags = p[15];
        break;
    case FWFR_COMMAND:
        f->u.command.seq = p[1]; f->u.command.sample = get16(p + 2); f->u.command.enable = p[4];
        f->u.command.knee = (int16_t)get16(p + 5); f->u.command.hip = (int16_t)get16(p + 7);
        break;
    default:
        f->u.status.seq = p[1]; f->u.status.frames_ok = get16(p + 2);
        f->u.status.crc_errors = get16(p + 4); f->u.status.cobs_errors = get16(p + 6);
        f->u.status.other_errors = get16(p + 8); f->u.status.watchdog_trips = get16(p + 10);
        f->u.status.version = p[12]; f->u.status.flags = p[13];
        break;
    }
    return FWFR_OK;
}

void fwfr_reader_init(fwfr_reader *reader)
{
    reader->length = 0;
    reader->overflow = 0;
}

int fwfr_reader_feed(fwfr_reader *r, uint8_t byte, fwfr_frame *frame, enum fwfr_error *error)
{
    *error = FWFR_OK;
    if (byte != 0) {
        if (r->length < FWFR_MAX_FRAME) {
            r->buffer[r->length++] = byte;
        } else if (!r->overflow) {
            r->overflow = 1;        /* counted once; the rest is dropped to the delimiter */
            *error = FWFR_COBS_ERROR;
        }
        return 0;
    }
    if (r->overflow || r->length == 0) {   /* the end of an overlong frame, or a resync */
        fwfr_reader_init(r);
        return 0;
    }
    *error = fwfr_decode(r->buffer, r->length, frame);
    fwfr_reader_init(r);
    return *error == FWFR_OK;
}
