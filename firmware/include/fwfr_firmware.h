/*
 * The Nucleo's control cycle behind a small hardware-abstraction interface
 * (firmware/PROTOCOL.md, "Behaviour"). No dynamic memory: the caller owns the state.
 *
 *   UART receive (interrupt or poll): fwfr_fw_receive(fw, bytes, n)
 *   500 Hz timer:                     fwfr_fw_cycle(fw)
 */
#ifndef FWFR_FIRMWARE_H
#define FWFR_FIRMWARE_H

#include "fwfr_protocol.h"

typedef struct {
    void *context;
    /* both AS5047 angles (counts of 2^14); returns nonzero on an encoder error */
    int (*read_encoders)(void *context, uint16_t *theta1, uint16_t *theta2);
    uint16_t (*read_hip)(void *context);                 /* 12-bit ADC */
    /* torque references, units of 1e-4 N·m; enabled = 0: actuators off, torques zero */
    void (*set_torques)(void *context, int16_t knee, int16_t hip, int enabled);
    void (*uart_write)(void *context, const uint8_t *bytes, size_t n);
    uint32_t (*micros)(void *context);                   /* free-running µs clock */
} fwfr_hal;

typedef struct {
    uint16_t period_us;        /* 2000 */
    uint16_t watchdog_cycles;  /* 25: 50 ms at 500 Hz */
    int16_t knee_limit;        /* |Γ2| limit, 1e-4 N·m */
    int16_t hip_limit;         /* |Γ3| limit, 1e-4 N·m */
    uint16_t status_every;     /* 50: STATUS at 10 Hz */
} fwfr_config;

typedef struct {
    fwfr_hal hal;
    fwfr_config config;
    fwfr_reader reader;
    uint8_t session;           /* 1 after an accepted HELLO */
    uint8_t answer_cycles;     /* the session's fixed delay: a command acts this many cycles
                                  after the sample it answers (HELLO) */
    uint16_t sample;
    uint8_t state_seq, status_seq, ack_seq;
    fwfr_command pending[FWFR_MAX_ANSWER_CYCLES];   /* received, not yet due (arrival order) */
    uint8_t pending_count;
    fwfr_command command;      /* the command applied (the newest that has come due) */
    uint8_t have_command;
    uint8_t received;          /* a valid command arrived in this session */
    uint16_t command_age;      /* cycles since the newest valid command arrived */
    uint8_t watchdog;          /* 1 while the watchdog holds the torques at zero */
    uint16_t last_theta1, last_theta2;
    uint16_t frames_ok, crc_errors, cobs_errors, other_errors, watchdog_trips;
    uint8_t flags;             /* the STATE flags of the last cycle */
} fwfr_firmware;

fwfr_config fwfr_default_config(void);
void fwfr_fw_init(fwfr_firmware *fw, const fwfr_hal *hal, const fwfr_config *config);
void fwfr_fw_receive(fwfr_firmware *fw, const uint8_t *bytes, size_t n);
void fwfr_fw_cycle(fwfr_firmware *fw);
/* the size of fwfr_firmware, for bindings that allocate it (the emulator, via ctypes) */
size_t fwfr_fw_size(void);
/* frames_ok, crc_errors, cobs_errors, other_errors, watchdog_trips, flags (for bindings) */
void fwfr_fw_counters(const fwfr_firmware *fw, uint16_t out[6]);

#endif
