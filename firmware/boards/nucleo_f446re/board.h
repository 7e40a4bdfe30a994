/*
 * NUCLEO-F446RE (STM32F446RE, Cortex-M4F): the board this port is for. The paper names
 * "an STM32 Nucleo" and no more; the F446RE is the common Nucleo-64 with an FPU. The pins
 * (docs, "The Nucleo port: pin map") are on the Arduino headers:
 *
 *   PC link      USART2 PA2 TX / PA3 RX (AF7): the ST-LINK's virtual COM port, 230400 8N1
 *   encoders     SPI1 PA5 SCK (D13), PA6 MISO (D12), PA7 MOSI (D11) (AF5), mode 1, 5.25 MHz;
 *                chip selects PB6 (D10) for θ1, PC7 (D9) for θ2, active low
 *   hip angle    ADC1 channel 0, PA0 (A0): the potentiometer, 12 bit
 *   knee torque  TIM3 channel 1, PB4 (D5) (AF2): the ESCON 36/3's PWM set value, 5 kHz;
 *                PA8 (D7): the ESCON's enable, high = enabled
 *   hip torque   USART1 PA9 TX (D8) / PA10 RX (D2) (AF7): the servo controller, 115200 8N1
 *   cycle        TIM2 update interrupt at the cycle rate; TIM5: the µs clock; DWT: cycles
 *
 * A neighbour board is a folder of its own beside this one: these pins, its clock tree.
 */
#ifndef FWFR_BOARD_H
#define FWFR_BOARD_H

#define BOARD_SYSCLK_HZ 84000000u     /* HSI 16 MHz -> PLL: /16 x336 /4 */
#define BOARD_APB1_HZ 42000000u       /* timers on APB1 run at twice that */
#define BOARD_APB2_HZ 84000000u
/* the PC link's rate: PROTOCOL.md's 230400 unless built with `make arm PC_BAUD=B` (the
 * bridge's serial.baud and the emulator's --baud must say the same) */
#ifndef BOARD_PC_BAUD
#define BOARD_PC_BAUD 230400u
#endif
#define BOARD_HIP_BAUD 115200u
#define BOARD_PWM_HZ 5000u
/* the drives' full scales (1e-4 N·m): the ESCON's set value at 90 % and the Jrk's span;
 * set them to what the drives are configured for (docs, "The Nucleo port") */
#define BOARD_KNEE_FULL_SCALE 6000
#define BOARD_HIP_FULL_SCALE 2000
/* the PIL image (make pil): the clock of QEMU's STM32F4 timers, which ignore the RCC */
#define BOARD_PIL_TIMER_HZ 1000000000u

#endif
