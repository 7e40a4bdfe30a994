/* The Nucleo's logic: handshake, fixed answer delay, watchdog, enable, torque limits, fault
 * flags, 500 Hz cycle. */
#include "fwfr_firmware.h"

#include <string.h>

fwfr_config fwfr_default_config(void)
{
    fwfr_config c;
    c.period_us = 2000;
    c.watchdog_cycles = 25;
    c.knee_limit = 6000;   /* 0.6 N·m: the scenario's limit (limits.torque) */
    c.hip_limit = 2000;    /* 0.2 N·m */
    c.status_every = 50;
    return c;
}

size_t fwfr_fw_size(void) { return sizeof(fwfr_firmware); }

void fwfr_fw_counters(const fwfr_firmware *fw, uint16_t out[6])
{
    out[0] = fw->frames_ok;
    out[1] = fw->crc_errors;
    out[2] = fw->cobs_errors;
    out[3] = fw->other_errors;
    out[4] = fw->watchdog_trips;
    out[5] = fw->flags;
}

void fwfr_fw_init(fwfr_firmware *fw, const fwfr_hal *hal, const fwfr_config *config)
{
    memset(fw, 0, sizeof *fw);
    fw->hal = *hal;
    fw->config = *config;
    fwfr_reader_init(&fw->reader);
    fw->hal.set_torques(fw->hal.context, 0, 0, 0);
}

static void send(fwfr_firmware *fw, const fwfr_frame *frame)
{
    uint8_t wire[FWFR_MAX_WIRE];
    size_t n = fwfr_encode(frame, wire, sizeof wire);
    if (n)
        fw->hal.uart_write(fw->hal.context, wire, n);
}

static void on_frame(fwfr_firmware *fw, const fwfr_frame *f)
{
    fwfr_frame ack;
    ++fw->frames_ok;
    if (f->type == FWFR_HELLO) {
        memset(&ack, 0, sizeof ack);
        ack.type = FWFR_HELLO_ACK;
        ack.u.hello_ack.seq = fw->ack_seq++;
        ack.u.hello_ack.version = FWFR_VERSION;
        ack.u.hello_ack.accepted = f->u.hello.version == FWFR_VERSION
            && f->u.hello.answer_cycles >= 1
            && f->u.hello.answer_cycles <= FWFR_MAX_ANSWER_CYCLES;
        ack.u.hello_ack.period_us = fw->config.period_us;
        /* a new session, or none: the torques are off until a command of this session */
        fw->session = ack.u.hello_ack.accepted;
        fw->answer_cycles = f->u.hello.answer_cycles;
        fw->sample = 0;
        fw->have_command = 0;
        fw->received = 0;
        fw->pending_count = 0;
        fw->hal.set_torques(fw->hal.context, 0, 0, 0);
        send(fw, &ack);
    } else if (f->type == FWFR_COMMAND && fw->session) {
        if (fw->pending_count == FWFR_MAX_ANSWER_CYCLES) {   /* the oldest gives way */
            memmove(fw->pending, fw->pending + 1,
                    sizeof fw->pending[0] * (FWFR_MAX_ANSWER_CYCLES - 1));
            --fw->pending_count;
        }
        fw->pending[fw->pending_count++] = f->u.command;
        fw->received = 1;
        fw->command_age = 0;
    } else {
        ++fw->other_errors;   /* a frame the Nucleo does not take (or not before HELLO) */
        --fw->frames_ok;
    }
}

void fwfr_fw_receive(fwfr_firmware *fw, const uint8_t *bytes, size_t n)
{
    size_t i;
    fwfr_frame frame;
    enum fwfr_error error;
    for (i = 0; i < n; ++i) {
        if (fwfr_reader_feed(&fw->reader, bytes[i], &frame, &error)) {
            on_frame(fw, &frame);
        } else if (error == FWFR_CRC_ERROR) {
            ++fw->crc_errors;
        } else if (error == FWFR_COBS_ERROR) {
            ++fw->cobs_errors;
        } else if (error != FWFR_OK) {
            ++fw->other_errors;
        }
    }
}

/* the newest pending command whose sample lies answer_cycles or more cycles back becomes
 * the applied one; it and every command that came before it leave the queue */
static void take_due(fwfr_firmware *fw)
{
    int i, newest = -1;
    for (i = 0; i < fw->pending_count; ++i) {
        uint16_t age = (uint16_t)(fw->sample - fw->pending[i].sample);
        if (age >= fw->answer_cycles && age < 0x8000u)
            newest = i;
    }
    if (newest < 0)
        return;
    fw->command = fw->pending[newest];
    fw->have_command = 1;
    fw->pending_count = (uint8_t)(fw->pending_count - (newest + 1));
    memmove(fw->pending, fw->pending + newest + 1, sizeof fw->pending[0] * fw->pending_count);
}

static int16_t clamp(int16_t value, int16_t limit, uint8_t *clamped)
{
    if (value > limit) { *clamped = 1; return limit; }
    if (value < -limit) { *clamped = 1; return (int16_t)-limit; }
    return value;
}

void fwfr_fw_cycle(fwfr_firmware *fw)
{
    fwfr_frame out;
    uint16_t theta1, theta2, hip;
    uint32_t now;
    int encoder_fault;
    uint8_t flags = 0, clamped = 0;
    if (!fw->session)
        return;   /* nothing is sent before the handshake */
    now = fw->hal.micros(fw->hal.context);
    encoder_fault = fw->hal.read_encoders(fw->hal.context, &theta1, &theta2);
    if (encoder_fault) {
        theta1 = fw->last_theta1;   /* the last good angle; torques off below */
        theta2 = fw->last_theta2;
        flags |= FWFR_ENCODER_FAULT;
    } else {
        fw->last_theta1 = theta1;
        fw->last_theta2 = theta2;
    }
    hip = fw->hal.read_hip(fw->hal.context);
    if (fw->received && fw->command_age < 0xFFFFu)
        ++fw->command_age;
    take_due(fw);
    /* the newest command arrived during the cycle before its age 1: at age watchdog_cycles
     * no valid command has arrived for watchdog_ms, and the torques go to zero */
    if (fw->received && fw->command_age >= fw->config.watchdog_cycles) {
        if (!fw->watchdog)
            ++fw->watchdog_trips;
        fw->watchdog = 1;
        /* a command from before the trip never drives again: the torques stay zero until
         * one received after it comes due */
        fw->have_command = 0;
        fw->pending_count = 0;
        flags |= FWFR_WATCHDOG;
    } else {
        fw->watchdog = 0;
    }
    if (fw->have_command && fw->command.enable && !fw->watchdog && !encoder_fault) {
        int16_t knee = clamp(fw->command.knee, fw->config.knee_limit, &clamped);
        int16_t hip_torque = clamp(fw->command.hip, fw->config.hip_limit, &clamped);
        fw->hal.set_torques(fw->hal.context, knee, hip_torque, 1);
        flags |= FWFR_ENABLED;
        if (clamped)
            flags |= FWFR_CLAMPED;
    } else {
        fw->hal.set_torques(fw->hal.context, 0, 0, 0);
    }
    fw->flags = flags;
    memset(&out, 0, sizeof out);
    out.type = FWFR_STATE;
    out.u.state.seq = fw->state_seq++;
    out.u.state.sample = fw->sample;
    out.u.state.time_us = now;
    out.u.state.theta1 = theta1;
    out.u.state.theta2 = theta2;
    out.u.state.hip = hip;
    out.u.state.command_seq = fw->have_command ? fw->command.seq : 0;
    out.u.state.flags = flags;
    send(fw, &out);
    if (fw->config.status_every && fw->sample % fw->config.status_every == 0) {
        memset(&out, 0, sizeof out);
        out.type = FWFR_STATUS;
        out.u.status.seq = fw->status_seq++;
        out.u.status.frames_ok = fw->frames_ok;
        out.u.status.crc_errors = fw->crc_errors;
        out.u.status.cobs_errors = fw->cobs_errors;
        out.u.status.other_errors = fw->other_errors;
        out.u.status.watchdog_trips = fw->watchdog_trips;
        out.u.status.version = FWFR_VERSION;
        out.u.status.flags = flags;
        send(fw, &out);
    }
    ++fw->sample;
}
