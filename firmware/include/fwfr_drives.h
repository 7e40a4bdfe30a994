/*
 * What the Nucleo says to its sensors and drives, as pure functions (host-tested, and on
 * the Cortex-M4 under QEMU): the AS5047 encoders' SPI frames, the ESCON 36/3's PWM set
 * value, and the hip servo controller's serial command.
 *
 * The hip: the paper says only "serial interface". Assumed here, and replaceable (one
 * function builds the bytes, firmware/boards/<board>/ sends them): a Pololu Jrk G2
 * motor controller (12-bit target, "compact protocol") in open-loop speed mode, whose
 * target sets the motor's duty cycle: 2048 is no drive, and the hip's torque maps
 * linearly onto 2048 +- FWFR_JRK_SPAN. At the low speeds of balancing, a DC motor's
 * torque follows its duty cycle (the back EMF is small); the hip's potentiometer is read
 * by the Nucleo's ADC, not through the Jrk.
 */
#ifndef FWFR_DRIVES_H
#define FWFR_DRIVES_H

#include <stddef.h>
#include <stdint.h>

/* AS5047 (AMS): 16-bit SPI frames, mode 1, even parity in bit 15 */
#define FWFR_AS5047_READ_ANGLE 0xFFFFu   /* read ANGLECOM (0x3FFF), parity set */
#define FWFR_AS5047_NOP 0xC000u          /* read NOP (0x0000): clocks the answer out */
#define FWFR_AS5047_OK 0
#define FWFR_AS5047_PARITY 1             /* the frame's parity is odd */
#define FWFR_AS5047_ERROR_FLAG 2         /* the encoder says its last command failed */

/* the 14-bit angle of an answer frame into *angle; FWFR_AS5047_OK, or why not */
int fwfr_as5047_angle(uint16_t frame, uint16_t *angle);

/* ESCON 36/3: PWM set value, 10 % of the period = -full_scale, 90 % = +full_scale,
 * 50 % = none (the ESCON is configured so); torques in units of 1e-4 N·m. Returns the
 * compare value for a timer of period_ticks ticks; beyond full scale, the 10/90 % ends. */
uint32_t fwfr_escon_compare(int16_t torque, int16_t full_scale, uint32_t period_ticks);

#define FWFR_JRK_SPAN 600   /* target counts from 2048 at full scale (of 2048) */
#define FWFR_JRK_STOP 0xFFu /* "motor off": the hip coasts */

/* the Jrk G2's command for a hip torque (1e-4 N·m; enabled = 0: motor off) into out;
 * returns its length (1 or 2 bytes) */
size_t fwfr_jrk_command(int16_t torque, int16_t full_scale, int enabled, uint8_t out[2]);

#endif
