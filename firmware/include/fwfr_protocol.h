/*
 * The Nucleo side of the PC <-> Nucleo protocol, version 2 (firmware/PROTOCOL.md).
 * C99, no dynamic memory, no I/O: frames in and out as byte buffers.
 */
#ifndef FWFR_PROTOCOL_H
#define FWFR_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#define FWFR_VERSION 2u
#define FWFR_MAX_ANSWER_CYCLES 4u   /* the longest fixed answer delay a HELLO may ask for */
#define FWFR_MAX_FRAME 64u   /* bytes between delimiters a receiver collects */
#define FWFR_MAX_WIRE 24u    /* the longest frame of this protocol on the wire */

enum fwfr_type {
    FWFR_HELLO = 0x01, FWFR_COMMAND = 0x02,
    FWFR_HELLO_ACK = 0x81, FWFR_STATE = 0x82, FWFR_STATUS = 0x83
};

enum fwfr_flag {
    FWFR_ENABLED = 0x01, FWFR_WATCHDOG = 0x02, FWFR_ENCODER_FAULT = 0x04, FWFR_CLAMPED = 0x08
};

/* why a frame was dropped: the counter it goes to */
enum fwfr_error {
    FWFR_OK = 0, FWFR_COBS_ERROR, FWFR_CRC_ERROR, FWFR_UNKNOWN_FRAME, FWFR_LENGTH_ERROR
};

/* answer_cycles: every COMMAND acts exactly this many cycles after the sample it answers
 * (0 in a version-1 HELLO, which had no such field) */
typedef struct { uint8_t seq, version, answer_cycles; } fwfr_hello;
typedef struct { uint8_t seq, version, accepted; uint16_t period_us; } fwfr_hello_ack;
typedef struct {
    uint8_t seq; uint16_t sample; uint32_t time_us;
    uint16_t theta1, theta2, hip; uint8_t command_seq, flags;
} fwfr_state;
typedef struct { uint8_t seq; uint16_t sample; uint8_t enable; int16_t knee, hip; } fwfr_command;
typedef struct {
    uint8_t seq; uint16_t frames_ok, crc_errors, cobs_errors, other_errors, watchdog_trips;
    uint8_t version, flags;
} fwfr_status;

typedef struct {
    uint8_t type;
    union {
        fwfr_hello hello; fwfr_hello_ack hello_ack; fwfr_state state;
        fwfr_command command; fwfr_status status;
    } u;
} fwfr_frame;

/* CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, xorout 0 (check 0x29B1) */
uint16_t fwfr_crc16(const uint8_t *data, size_t n);

/* COBS; both return the output length, or 0 if out_size is too small / the input is bad */
size_t fwfr_cobs_encode(const uint8_t *in, size_t n, uint8_t *out, size_t out_size);
size_t fwfr_cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t out_size);

/* a frame -> wire bytes (COBS, CRC, delimiter); returns the length, 0 on a bad type */
size_t fwfr_encode(const fwfr_frame *frame, uint8_t *out, size_t out_size);

/* the bytes between two delimiters -> a frame; returns FWFR_OK or the error */
enum fwfr_error fwfr_decode(const uint8_t *encoded, size_t n, fwfr_frame *frame);

/* a stream of bytes -> frames, one byte at a time */
typedef struct {
    uint8_t buffer[FWFR_MAX_FRAME];
    size_t length;
    uint8_t overflow;
} fwfr_reader;

void fwfr_reader_init(fwfr_reader *reader);

/*
 * Feed one byte. Returns 1 and fills *frame when the byte completed a valid frame; returns
 * 0 otherwise, with *error set to the reason when it completed an invalid one (else FWFR_OK).
 */
int fwfr_reader_feed(fwfr_reader *reader, uint8_t byte, fwfr_frame *frame,
                     enum fwfr_error *error);

#endif
