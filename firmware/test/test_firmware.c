/*
 * Host tests of the firmware core: the shared vectors (firmware/test/vectors.txt), the
 * cycle's logic against a fake HAL, and a fuzz of the decoders.
 *
 *   test_firmware VECTORS_FILE [FUZZ_FRAMES]     exit 0 when every check passed
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fwfr_drives.h"
#include "fwfr_firmware.h"

static int failures;
#define CHECK(cond, ...) do { if (!(cond)) { ++failures; fprintf(stderr, "FAIL %s:%d: ", \
    __FILE__, __LINE__); fprintf(stderr, __VA_ARGS__); fputc('\n', stderr); } } while (0)

static size_t unhex(const char *text, uint8_t *out, size_t size)
{
    size_t n = 0;
    unsigned byte;
    if (strcmp(text, "-") == 0)
        return 0;
    while (text[0] && text[1] && n < size && sscanf(text, "%2x", &byte) == 1) {
        out[n++] = (uint8_t)byte;
        text += 2;
    }
    return n;
}

static long field(const char *line, const char *name)
{
    char key[32];
    const char *at;
    snprintf(key, sizeof key, " %s=", name);
    at = strstr(line, key);
    return at ? strtol(at + strlen(key), NULL, 10) : -999999;
}

static int frame_from_fields(const char *type, const char *l, fwfr_frame *f)
{
    memset(f, 0, sizeof *f);
    if (strcmp(type, "HELLO") == 0) {
        f->type = FWFR_HELLO;
        f->u.hello.seq = (uint8_t)field(l, "seq"); f->u.hello.version = (uint8_t)field(l, "version");
        f->u.hello.answer_cycles = (uint8_t)field(l, "answer_cycles");
    } else if (strcmp(type, "HELLO_ACK") == 0) {
        f->type = FWFR_HELLO_ACK;
        f->u.hello_ack.seq = (uint8_t)field(l, "seq");
        f->u.hello_ack.version = (uint8_t)field(l, "version");
        f->u.hello_ack.accepted = (uint8_t)field(l, "accepted");
        f->u.hello_ack.period_us = (uint16_t)field(l, "period_us");
    } else if (strcmp(type, "STATE") == 0) {
        f->type = FWFR_STATE;
        f->u.state.seq = (uint8_t)field(l, "seq"); f->u.state.sample = (uint16_t)field(l, "sample");
        f->u.state.time_us = (uint32_t)strtoul(strstr(l, " time_us=") + 9, NULL, 10);
        f->u.state.theta1 = (uint16_t)field(l, "theta1");
        f->u.state.theta2 = (uint16_t)field(l, "theta2");
        f->u.state.hip = (uint16_t)field(l, "hip");
        f->u.state.command_seq = (uint8_t)field(l, "command_seq");
        f->u.state.flags = (uint8_t)field(l, "flags");
    } else if (strcmp(type, "COMMAND") == 0) {
        f->type = FWFR_COMMAND;
        f->u.command.seq = (uint8_t)field(l, "seq");
        f->u.command.sample = (uint16_t)field(l, "sample");
        f->u.command.enable = (uint8_t)field(l, "enable");
        f->u.command.knee = (int16_t)field(l, "knee"); f->u.command.hip = (int16_t)field(l, "hip");
    } else if (strcmp(type, "STATUS") == 0) {
        f->type = FWFR_STATUS;
        f->u.status.seq = (uint8_t)field(l, "seq");
        f->u.status.frames_ok = (uint16_t)field(l, "frames_ok");
        f->u.status.crc_errors = (uint16_t)field(l, "crc_errors");
        f->u.status.cobs_errors = (uint16_t)field(l, "cobs_errors");
        f->u.status.other_errors = (uint16_t)field(l, "other_errors");
        f->u.status.watchdog_trips = (uint16_t)field(l, "watchdog_trips");
        f->u.status.version = (uint8_t)field(l, "version");
        f->u.status.flags = (uint8_t)field(l, "flags");
    } else {
        return 0;
    }
    return 1;
}

static int vectors(const char *path)
{
    FILE *file = fopen(path, "r");
    char line[2048], kind[16], a[1024], b[1024], c[32];
    uint8_t x[300], y[300], z[300];
    int count = 0;
    if (!file) {
        fprintf(stderr, "cannot open %s\n", path);
        return -1;
    }
    while (fgets(line, sizeof line, file)) {
        size_t nx, ny, nz;
        if (line[0] == '#' || sscanf(line, "%15s %1023s %1023s", kind, a, b) < 3)
            continue;
        nx = unhex(a, x, sizeof x);
        ++count;
        if (strcmp(kind, "crc") == 0) {
            CHECK(fwfr_crc16(x, nx) == strtoul(b, NULL, 16), "crc of %s", a);
        } else if (strcmp(kind, "cobs") == 0) {
            ny = unhex(b, y, sizeof y);
            nz = fwfr_cobs_encode(x, nx, z, sizeof z);
            CHECK(nz == ny && memcmp(z, y, ny) == 0, "cobs encode of %s", a);
            nz = fwfr_cobs_decode(y, ny, z, sizeof z);
            CHECK(nz == nx && memcmp(z, x, nx) == 0, "cobs decode of %s", b);
        } else if (strcmp(kind, "frame") == 0) {
            fwfr_frame want, got;
            CHECK(frame_from_fields(b, line, &want), "type %s", b);
            nz = fwfr_encode(&want, z, sizeof z);
            CHECK(nz == nx && memcmp(z, x, nx) == 0, "encode %s", line);
            CHECK(fwfr_decode(x, nx - 1, &got) == FWFR_OK && memcmp(&got, &want, sizeof got) == 0,
                  "decode %s", line);
        } else if (strcmp(kind, "bad") == 0) {
            fwfr_frame got;
            enum fwfr_error want = strcmp(b, "cobs") == 0 ? FWFR_COBS_ERROR
                : strcmp(b, "crc") == 0 ? FWFR_CRC_ERROR
                : strcmp(b, "unknown") == 0 ? FWFR_UNKNOWN_FRAME : FWFR_LENGTH_ERROR;
            sscanf(line, "%*s %*s %31s", c);
            CHECK(fwfr_decode(x, nx, &got) == want, "bad %s: not a %s error", a, c);
        }
    }
    fclose(file);
    return count;
}

/* --- a fake board ------------------------------------------------------------------- */
typedef struct {
    uint16_t theta1, theta2, hip;
    int encoder_fault;
    int16_t knee, hip_torque;
    int enabled;
    uint8_t out[4096];
    size_t out_length;
    uint32_t now;
} board;

static int read_encoders(void *c, uint16_t *t1, uint16_t *t2)
{
    board *b = c;
    *t1 = b->theta1; *t2 = b->theta2;
    return b->encoder_fault;
}
static uint16_t read_hip(void *c) { return ((board *)c)->hip; }
static void set_torques(void *c, int16_t knee, int16_t hip, int enabled)
{
    board *b = c;
    b->knee = knee; b->hip_torque = hip; b->enabled = enabled;
}
static void uart_write(void *c, const uint8_t *bytes, size_t n)
{
    board *b = c;
    if (b->out_length + n <= sizeof b->out) {
        memcpy(b->out + b->out_length, bytes, n);
        b->out_length += n;
    }
}
static uint32_t micros(void *c) { return ((board *)c)->now += 2000; }

static void start(fwfr_firmware *fw, board *b)
{
    fwfr_hal hal = {0};
    fwfr_config config = fwfr_default_config();
    memset(b, 0, sizeof *b);
    hal.context = b; hal.read_encoders = read_encoders; hal.read_hip = read_hip;
    hal.set_torques = set_torques; hal.uart_write = uart_write; hal.micros = micros;
    fwfr_fw_init(fw, &hal, &config);
}

static void give(fwfr_firmware *fw, const fwfr_frame *f)
{
    uint8_t wire[FWFR_MAX_WIRE];
    size_t n = fwfr_encode(f, wire, sizeof wire);
    fwfr_fw_receive(fw, wire, n);
}

static fwfr_frame hello(uint8_t version, uint8_t answer_cycles)
{
    fwfr_frame f;
    memset(&f, 0, sizeof f);
    f.type = FWFR_HELLO; f.u.hello.version = version; f.u.hello.answer_cycles = answer_cycles;
    return f;
}

static fwfr_frame command(uint8_t seq, int16_t knee, int16_t hip, uint8_t enable)
{
    fwfr_frame f;
    memset(&f, 0, sizeof f);
    f.type = FWFR_COMMAND; f.u.command.seq = seq; f.u.command.enable = enable;
    f.u.command.knee = knee; f.u.command.hip = hip;
    return f;
}

static fwfr_frame answer(uint8_t seq, uint16_t sample, int16_t knee)
{
    fwfr_frame f = command(seq, knee, 0, 1);
    f.u.command.sample = sample;
    return f;
}

/* the frames the board has sent, decoded; returns how many */
static int sent(board *b, fwfr_frame *frames, int max)
{
    fwfr_reader r;
    fwfr_frame f;
    enum fwfr_error e;
    size_t i;
    int n = 0;
    fwfr_reader_init(&r);
    for (i = 0; i < b->out_length; ++i)
        if (fwfr_reader_feed(&r, b->out[i], &f, &e) && n < max)
            frames[n++] = f;
    b->out_length = 0;
    return n;
}

static void logic(void)
{
    static fwfr_firmware fw;
    board b;
    fwfr_frame frames[64], f;
    int n, i;
    uint8_t wire[FWFR_MAX_WIRE];
    size_t w;

    start(&fw, &b);
    fwfr_fw_cycle(&fw);
    CHECK(b.out_length == 0, "nothing is sent before the handshake");
    f = hello(3, 1);
    give(&fw, &f);
    n = sent(&b, frames, 64);
    CHECK(n == 1 && frames[0].type == FWFR_HELLO_ACK && !frames[0].u.hello_ack.accepted
          && frames[0].u.hello_ack.version == FWFR_VERSION, "version 3 is refused, naming 2");
    fwfr_fw_cycle(&fw);
    CHECK(b.out_length == 0 && !b.enabled, "a refused session sends nothing");
    {   /* a version-1 HELLO (3 bytes, the vector of protocol version 1) */
        static const uint8_t version1[] = {0x02, 0x01, 0x04, 0x01, 0x8d, 0xeb, 0x00};
        fwfr_fw_receive(&fw, version1, sizeof version1);
        n = sent(&b, frames, 64);
        CHECK(n == 1 && frames[0].type == FWFR_HELLO_ACK && !frames[0].u.hello_ack.accepted
              && frames[0].u.hello_ack.version == FWFR_VERSION, "a version-1 HELLO is refused");
    }
    for (i = 0; i <= (int)FWFR_MAX_ANSWER_CYCLES + 1; i += (int)FWFR_MAX_ANSWER_CYCLES + 1) {
        f = hello(FWFR_VERSION, (uint8_t)i);
        give(&fw, &f);
        n = sent(&b, frames, 64);
        CHECK(n == 1 && !frames[0].u.hello_ack.accepted, "answer_cycles %d is refused", i);
    }

    f = hello(FWFR_VERSION, 1);
    give(&fw, &f);
    n = sent(&b, frames, 64);
    CHECK(n == 1 && frames[0].u.hello_ack.accepted && frames[0].u.hello_ack.period_us == 2000,
          "version 2 accepted");
    b.theta1 = 5006; b.theta2 = 15230; b.hip = 2048;
    fwfr_fw_cycle(&fw);
    n = sent(&b, frames, 64);
    CHECK(n == 2 && frames[0].type == FWFR_STATE && frames[1].type == FWFR_STATUS,
          "first cycle: STATE and STATUS");
    CHECK(frames[0].u.state.sample == 0 && frames[0].u.state.theta1 == 5006
          && frames[0].u.state.hip == 2048 && !b.enabled, "STATE carries the readings");

    f = command(5, 1234, -30000, 1);   /* the hip torque is beyond its limit */
    give(&fw, &f);
    fwfr_fw_cycle(&fw);
    n = sent(&b, frames, 64);
    CHECK(b.enabled && b.knee == 1234 && b.hip_torque == -2000, "applied, hip clamped");
    CHECK(n == 1 && (frames[0].u.state.flags & (FWFR_ENABLED | FWFR_CLAMPED))
          == (FWFR_ENABLED | FWFR_CLAMPED) && frames[0].u.state.command_seq == 5, "flags");

    /* a corrupt command does not change the torques, and is counted */
    f = command(6, -1000, 0, 1);
    w = fwfr_encode(&f, wire, sizeof wire);
    wire[3] ^= 0x10;
    fwfr_fw_receive(&fw, wire, w);
    fwfr_fw_cycle(&fw);
    CHECK(b.knee == 1234 && fw.crc_errors + fw.cobs_errors + fw.other_errors == 1,
          "a bad frame holds the last valid command");

    /* the watchdog: 24 more cycles of 2 ms hold the command, the 25th (50 ms) zeroes it */
    for (i = 0; i < 30; ++i)
        fwfr_fw_cycle(&fw);
    n = sent(&b, frames, 64);
    CHECK(!b.enabled && b.knee == 0 && fw.watchdog_trips == 1
          && (frames[n - 1].u.state.flags & FWFR_WATCHDOG), "watchdog zeroes the torques");
    f = command(7, 100, 100, 1);
    give(&fw, &f);
    fwfr_fw_cycle(&fw);
    CHECK(b.enabled && b.knee == 100, "a new command after the watchdog is applied");
    f = command(8, 100, 100, 0);
    give(&fw, &f);
    fwfr_fw_cycle(&fw);
    CHECK(!b.enabled && b.knee == 0, "enable 0 switches the actuators off");
    f = command(9, 100, 100, 1);
    give(&fw, &f);
    b.encoder_fault = 1;
    b.theta1 = 1;
    fwfr_fw_cycle(&fw);
    n = sent(&b, frames, 64);
    CHECK(!b.enabled && (frames[n - 1].u.state.flags & FWFR_ENCODER_FAULT)
          && frames[n - 1].u.state.theta1 == 5006, "an encoder fault: last angle, torques off");
}

/* answer_cycles 2: a command acts exactly two cycles after its sample, early or not */
static void fixed_delay(void)
{
    static fwfr_firmware fw;
    board b;
    fwfr_frame frames[8], f;
    int n;
    start(&fw, &b);
    f = hello(FWFR_VERSION, 2);
    give(&fw, &f);
    fwfr_fw_cycle(&fw);                       /* sample 0 */
    f = answer(0, 0, 111);                    /* its answer, at once */
    give(&fw, &f);
    fwfr_fw_cycle(&fw);                       /* sample 1: not due */
    CHECK(!b.enabled, "an answer to sample 0 is not applied at sample 1");
    f = answer(1, 1, 222);
    give(&fw, &f);
    sent(&b, frames, 8);
    fwfr_fw_cycle(&fw);                       /* sample 2: the answer to 0 */
    n = sent(&b, frames, 8);
    CHECK(b.enabled && b.knee == 111 && n == 1 && frames[0].u.state.command_seq == 0,
          "the answer to sample 0 acts at sample 2 (STATE names it: command_seq 0)");
    fwfr_fw_cycle(&fw);                       /* sample 3: the answer to 1 */
    n = sent(&b, frames, 8);
    CHECK(b.knee == 222 && frames[0].u.state.command_seq == 1, "the answer to 1 acts at 3");
    fwfr_fw_cycle(&fw);                       /* sample 4: no answer to 2 came: 222 holds */
    CHECK(b.knee == 222, "a missing answer holds the last one");
    f = answer(2, 2, 333);                    /* late: acts at once */
    give(&fw, &f);
    f = answer(3, 4, 444);                    /* early: waits for sample 6 */
    give(&fw, &f);
    fwfr_fw_cycle(&fw);                       /* sample 5 */
    CHECK(b.knee == 333, "a late answer acts at the next cycle");
    fwfr_fw_cycle(&fw);                       /* sample 6 */
    CHECK(b.knee == 444, "and the next answer on its own cycle");
}

static uint32_t rng = 12345u;
static uint32_t next(void) { rng = rng * 1664525u + 1013904223u; return rng >> 8; }

static void fuzz(long frames)
{
    static fwfr_firmware fw;
    board b;
    fwfr_frame f, got;
    uint8_t wire[80];
    long i, valid_commands = 0, enabled_without = 0;
    size_t n, k;
    start(&fw, &b);
    f = hello(FWFR_VERSION, 1);
    give(&fw, &f);
    for (i = 0; i < frames; ++i) {
        if (i % 2) {   /* random bytes */
            n = 1 + next() % 70;
            for (k = 0; k < n; ++k)
                wire[k] = (uint8_t)next();
        } else {       /* a valid command with 1-3 bytes changed */
            f = command((uint8_t)i, (int16_t)next(), (int16_t)next(), 1);
            n = fwfr_encode(&f, wire, sizeof wire);
            for (k = 0; k < 1 + next() % 3; ++k)
                wire[next() % n] ^= (uint8_t)(1u + next() % 255u);   /* always a change */
        }
        for (k = 0; k < n; ++k)   /* what would the decoder make of it? */
            if (wire[k] == 0)
                break;
        if (k > 0 && fwfr_decode(wire, k, &got) == FWFR_OK && got.type == FWFR_COMMAND)
            ++valid_commands;
        fwfr_fw_receive(&fw, wire, n);
        fwfr_fw_receive(&fw, (const uint8_t *)"", 1);   /* a delimiter */
        fwfr_fw_cycle(&fw);
        if (b.enabled && valid_commands == 0)
            ++enabled_without;
        b.out_length = 0;
    }
    CHECK(enabled_without == 0, "torques enabled without a valid command");
    printf("fuzz: %ld random or mutated frames fed, %ld of them valid commands by chance\n",
           frames, valid_commands);
}

/* the encoders' frames, the ESCON's set value and the hip servo's command */
static void drives(void)
{
    uint16_t angle = 0xFFFFu;
    uint8_t bytes[2] = {0, 0};
    CHECK(fwfr_as5047_angle(0x0000u, &angle) == FWFR_AS5047_OK && angle == 0, "as5047 0");
    CHECK(fwfr_as5047_angle(0x8001u, &angle) == FWFR_AS5047_OK && angle == 1, "as5047 1");
    CHECK(fwfr_as5047_angle(0x3FFFu, &angle) == FWFR_AS5047_OK && angle == 0x3FFFu,
          "as5047 full");
    CHECK(fwfr_as5047_angle(0x0001u, &angle) == FWFR_AS5047_PARITY, "as5047 parity");
    CHECK(fwfr_as5047_angle(0xBFFFu, &angle) == FWFR_AS5047_PARITY, "as5047 parity 2");
    CHECK(fwfr_as5047_angle(0xC000u, &angle) == FWFR_AS5047_ERROR_FLAG, "as5047 flag");
    CHECK(fwfr_escon_compare(0, 6000, 16800u) == 8400u, "escon zero");
    CHECK(fwfr_escon_compare(6000, 6000, 16800u) == 15120u, "escon +full (90 %%)");
    CHECK(fwfr_escon_compare(-6000, 6000, 16800u) == 1680u, "escon -full (10 %%)");
    CHECK(fwfr_escon_compare(32000, 6000, 16800u) == 15120u, "escon beyond full");
    CHECK(fwfr_escon_compare(3000, 6000, 16800u) == 11760u, "escon half");
    CHECK(fwfr_jrk_command(100, 2000, 0, bytes) == 1 && bytes[0] == 0xFFu, "jrk off");
    CHECK(fwfr_jrk_command(0, 2000, 1, bytes) == 2 && bytes[0] == 0xC0u && bytes[1] == 0x40u,
          "jrk zero: target 2048");
    CHECK(fwfr_jrk_command(2000, 2000, 1, bytes) == 2 && bytes[0] == 0xD8u &&
          bytes[1] == 0x52u, "jrk +full: target 2648");
    CHECK(fwfr_jrk_command(-2000, 2000, 1, bytes) == 2 && bytes[0] == 0xC8u &&
          bytes[1] == 0x2Du, "jrk -full: target 1448");
}

int main(int argc, char **argv)
{
    int count;
    if (argc < 2) {
        fprintf(stderr, "usage: %s VECTORS_FILE [FUZZ_FRAMES]\n", argv[0]);
        return 2;
    }
    count = vectors(argv[1]);
    CHECK(count > 20, "only %d vectors read from %s", count, argv[1]);
    logic();
    fixed_delay();
    drives();
    fuzz(argc > 2 ? atol(argv[2]) : 1000000L);
    printf("vectors: %d; %s\n", count, failures ? "FAILED" : "all passed");
    return failures ? 1 : 0;
}
