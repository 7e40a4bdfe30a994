/*
 * The firmware-in-the-loop image's leaves (board.c's seams, -DFWFR_PIL): the robot's
 * sensors and drives, reached over USART3 of QEMU's emulated STM32F4 (a Unix socket to
 * the plant simulation on the PC: fwfr_takeoff/hardware/pil.py).
 *
 * Messages, image -> plant (the plant answers the two reads, in order):
 *   'S' encoder(u8) frame(u16 LE)       one SPI frame with an AS5047; answer: its frame (u16)
 *   'A'                                 one conversion of the hip's ADC; answer: u16, 12 bit
 *   'E' compare(u32) period(u32) enable(u8)   the ESCON's PWM set value and enable
 *   'H' n(u8) bytes[n]                  the hip drive's command (the Jrk G2's frame)
 *   'C' cycle(u32) waited(u32) sample(u16)   the cost of the cycle just run, and of its
 *                                       waits for the plant's answers (SysTick ticks of the
 *                                       CPU clock: under -icount, instructions), and its
 *                                       sample in the session (its STATE's: a HELLO starts
 *                                       a session at 0, so the plant cannot count it)
 * The plant treats the θ1 encoder's READ ANGLE frame as the start of a cycle. An answer
 * that does not come within PIL_ANSWER_TIMEOUT_US reads as an encoder error and a
 * railed ADC (the torques go off by the core's own rules).
 */
#ifndef FWFR_PIL_LINK_H
#define FWFR_PIL_LINK_H

#include <stddef.h>
#include <stdint.h>

#define PIL_ANSWER_TIMEOUT_US 20000u

void pil_link_init(uint32_t timer_hz);
uint16_t pil_encoder_frame(unsigned encoder, uint16_t out);
uint16_t pil_hip_adc(void);
void pil_escon(uint32_t compare, uint32_t period, int enabled);
void pil_hip_drive(const uint8_t *bytes, size_t n);
void pil_cycle_cost(uint32_t ticks, uint16_t sample);

#endif
