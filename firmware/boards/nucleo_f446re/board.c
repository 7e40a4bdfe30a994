/*
 * NUCLEO-F446RE: the clock, the pins, the peripherals and the HAL of fwfr_firmware.h, and
 * the main loop (board.h has the pin map).
 *
 * The same file builds the image for the emulated STM32F4 of the firmware-in-the-loop
 * runs (`make pil`, -DFWFR_PIL: QEMU's netduinoplus2, an STM32F405 whose USARTs, timers
 * and interrupts sit where the F446's do). It differs only in the seams below, each a
 * small function with both implementations side by side: the waits on the clock's ready
 * bits (QEMU has no RCC), the cycle counter (no DWT), the timers' clock, and the reads and
 * writes of the robot's sensors and drives, which in the PIL image go over USART3 to the
 * project's plant simulation on the PC (pil_link.h: the messages). The main loop, the
 * rings, the USART driver, the cycle timer and its interrupt, the protocol and the
 * control-cycle logic are the same code in both.
 *
 * Everything of the firmware core runs in the main loop, never in an interrupt: the
 * cycle timer's interrupt only marks the cycle due, and the PC link's receive interrupt
 * only fills a ring. So the cycle and the frames received never run at once, and the
 * core needs no locks. The transmit side is a ring emptied by the USART's interrupt: a
 * STATE (up to 24 bytes, 1 ms at 230400 bit/s) never blocks the loop.
 *
 * The torques are off from reset (the ESCON's enable low, its set value at 50 %, the
 * hip's motor off) until the core enables them: after a HELLO, with a valid command, and
 * again on any watchdog trip or encoder error (the core's rules).
 */
#include <stddef.h>
#include <stdint.h>

#include "board.h"
#include "fwfr_drives.h"
#include "fwfr_firmware.h"
#include "stm32f446.h"
#ifdef FWFR_PIL
#include "pil_link.h"
#endif

#define RING 256u   /* bytes; a power of two */

typedef struct {
    volatile uint8_t data[RING];
    volatile uint16_t head, tail;   /* head: written by the producer, tail: by the consumer */
} ring;

static ring rx, tx;
static volatile uint8_t cycle_due;
/* the longest cycle so far in CPU cycles (DWT), for a debugger: `print fwfr_cycle_max` */
volatile uint32_t fwfr_cycle_max;
static fwfr_firmware firmware;

static void pin_write(uint32_t port, unsigned pin, int high);

static int ring_put(ring *r, uint8_t byte)
{
    uint16_t next = (uint16_t)((r->head + 1u) & (RING - 1u));
    if (next == r->tail)
        return 0;   /* full: the byte is dropped (the protocol's CRC and COBS see it) */
    r->data[r->head] = byte;
    r->head = next;
    return 1;
}

static int ring_get(ring *r, uint8_t *byte)
{
    if (r->tail == r->head)
        return 0;
    *byte = r->data[r->tail];
    r->tail = (uint16_t)((r->tail + 1u) & (RING - 1u));
    return 1;
}

/* --- the seams ---------------------------------------------------------------------- */
/* the clock tree's ready bits: wait until (register & mask) == value */
static void wait_for(volatile uint32_t *reg, uint32_t mask, uint32_t value)
{
#ifdef FWFR_PIL
    (void)reg; (void)mask; (void)value;   /* QEMU has no RCC: its ready bits read 0 */
#else
    while ((*reg & mask) != value) {
    }
#endif
}

/* the clock of TIM2..TIM5 (Hz): on the F446 twice APB1's, in QEMU its timers' own */
static uint32_t timer_clock_hz(void)
{
#ifdef FWFR_PIL
    return BOARD_PIL_TIMER_HZ;
#else
    return 2u * BOARD_APB1_HZ;
#endif
}

/* TIM2's prescaler and reload for a cycle of period_us: on the F446, ticks of 1 µs and
 * period_us of them. QEMU 7.2's timer model makes every period its reload plus the count
 * the timer had at its last update event (UG) since reset, so the PIL image counts its
 * clock's nanoseconds and takes off the time since reset (read before the first write,
 * when the count is that time); the UG a few instructions later leaves an error of as many
 * nanoseconds */
static void cycle_timer_period(uint16_t period_us)
{
#ifdef FWFR_PIL
    uint32_t period_ns = (uint32_t)period_us * 1000u;
    uint32_t since_reset = TIM_CNT(TIM2_BASE);
    TIM_PSC(TIM2_BASE) = 0u;
    TIM_ARR(TIM2_BASE) = since_reset < period_ns / 2u ? period_ns - since_reset : period_ns;
#else
    TIM_PSC(TIM2_BASE) = timer_clock_hz() / 1000000u - 1u;   /* 1 MHz */
    TIM_ARR(TIM2_BASE) = (uint32_t)period_us - 1u;
#endif
}

/* a free-running counter of CPU clock cycles, for the cycle's cost */
static void cycle_counter_start(void)
{
#ifdef FWFR_PIL
    SYST_RVR = 0x00FFFFFFu;   /* QEMU has no DWT: SysTick at the CPU clock, counting down */
    SYST_CVR = 0u;
    SYST_CSR = SYST_CSR_ENABLE | SYST_CSR_CLKSOURCE;
#else
    DEMCR |= DEMCR_TRCENA;
    DWT_CYCCNT = 0u;
    DWT_CTRL |= DWT_CTRL_CYCCNTENA;
#endif
}

static uint32_t cycles_since(uint32_t start)
{
#ifdef FWFR_PIL
    return (start - SYST_CVR) & 0x00FFFFFFu;   /* start: a SysTick value; 24 bits */
#else
    return DWT_CYCCNT - start;
#endif
}

static uint32_t cycle_counter(void)
{
#ifdef FWFR_PIL
    return SYST_CVR;
#else
    return DWT_CYCCNT;
#endif
}

/* the PC link's transmit interrupt, while the ring has bytes: on the F446 the USART raises
 * it as long as TXEIE is set and its data register is empty; QEMU 7.2's USART raises none
 * for TXE (only for RXNE), so the PIL image pends it itself */
static void pc_tx_interrupt(void)
{
#ifdef FWFR_PIL
    NVIC_ISPR(IRQ_USART2 / 32u) = 1u << (IRQ_USART2 % 32u);
#endif
}

/* one 16-bit SPI frame with an AS5047 (0: θ1, 1: θ2), its chip select low around it */
static uint16_t encoder_frame(unsigned encoder, uint16_t out)
{
#ifdef FWFR_PIL
    return pil_encoder_frame(encoder, out);
#else
    static const uint32_t cs_port[2] = {GPIOB_BASE, GPIOC_BASE};
    static const unsigned cs_pin[2] = {6, 7};
    uint16_t in;
    pin_write(cs_port[encoder], cs_pin[encoder], 0);
    SPI_DR(SPI1_BASE) = out;
    while (!(SPI_SR(SPI1_BASE) & SPI_SR_RXNE)) {
    }
    in = (uint16_t)SPI_DR(SPI1_BASE);
    while (SPI_SR(SPI1_BASE) & SPI_SR_BSY) {
    }
    pin_write(cs_port[encoder], cs_pin[encoder], 1);   /* CS high >= 350 ns between frames */
    return in;
#endif
}

/* one conversion of the hip's potentiometer (ADC1 channel 0, 12 bit) */
static uint16_t hip_adc(void)
{
#ifdef FWFR_PIL
    return pil_hip_adc();
#else
    ADC_CR2 |= ADC_CR2_SWSTART;
    while (!(ADC_SR & ADC_SR_EOC)) {
    }
    return (uint16_t)(ADC_DR & 0x0FFFu);
#endif
}

/* the ESCON's PWM set value (TIM3's compare, of a period of `period` ticks) and enable */
static void escon_write(uint32_t compare, uint32_t period, int enabled)
{
#ifdef FWFR_PIL
    pil_escon(compare, period, enabled);
#else
    (void)period;
    TIM_CCR1(TIM3_BASE) = compare;
    pin_write(GPIOA_BASE, 8, enabled);
#endif
}

/* the hip drive's command bytes (the Jrk G2 on USART1) */
static void hip_drive_write(const uint8_t *bytes, size_t n)
{
#ifdef FWFR_PIL
    pil_hip_drive(bytes, n);
#else
    size_t i;
    for (i = 0; i < n; ++i) {   /* 2 bytes: 0.17 ms at 115200 bit/s */
        while (!(USART_SR(USART1_BASE) & USART_SR_TXE)) {
        }
        USART_DR(USART1_BASE) = bytes[i];
    }
#endif
}

/* --- clock and pins ------------------------------------------------------------------ */
static void clock_init(void)
{
    RCC_CR |= RCC_CR_HSION;
    wait_for(&RCC_CR, RCC_CR_HSIRDY, RCC_CR_HSIRDY);
    /* HSI 16 MHz / M 16 = 1 MHz, x N 336 = 336 MHz, / P 4 = 84 MHz; Q 7, R 2 (unused) */
    RCC_PLLCFGR = 16u | (336u << 6) | (1u << 16) | (7u << 24) | (2u << 28);
    RCC_CR |= RCC_CR_PLLON;
    wait_for(&RCC_CR, RCC_CR_PLLRDY, RCC_CR_PLLRDY);
    FLASH_ACR = 2u | FLASH_ACR_PRFTEN | FLASH_ACR_ICEN | FLASH_ACR_DCEN;   /* 2 wait states */
    RCC_CFGR = RCC_CFGR_PPRE1_DIV2 | RCC_CFGR_SW_PLL;   /* AHB /1, APB1 /2, APB2 /1 */
    wait_for(&RCC_CFGR, RCC_CFGR_SWS_MASK, RCC_CFGR_SWS_PLL);
}

static void pin_mode(uint32_t port, unsigned pin, uint32_t mode, uint32_t alternate)
{
    GPIO_MODER(port) = (GPIO_MODER(port) & ~(3u << (2 * pin))) | (mode << (2 * pin));
    GPIO_OSPEEDR(port) |= 2u << (2 * pin);   /* fast */
    if (mode == GPIO_MODE_AF) {
        if (pin < 8)
            GPIO_AFRL(port) = (GPIO_AFRL(port) & ~(0xFu << (4 * pin))) |
                              (alternate << (4 * pin));
        else
            GPIO_AFRH(port) = (GPIO_AFRH(port) & ~(0xFu << (4 * (pin - 8)))) |
                              (alternate << (4 * (pin - 8)));
    }
}

static void pin_write(uint32_t port, unsigned pin, int high)
{
    GPIO_BSRR(port) = high ? (1u << pin) : (1u << (pin + 16));
}

/* --- the peripherals --------------------------------------------------------------- */
/* the PC link's divider (oversampling by 16) misses its rate by at most 2 %: beyond, the
 * UARTs' clocks drift apart within a frame (a build with a PC_BAUD this clock cannot make
 * stops here) */
#define PC_BRR ((BOARD_APB1_HZ + BOARD_PC_BAUD / 2u) / BOARD_PC_BAUD)
typedef char pc_baud_within_2_percent[
    (BOARD_APB1_HZ / PC_BRR > BOARD_PC_BAUD ? BOARD_APB1_HZ / PC_BRR - BOARD_PC_BAUD
                                             : BOARD_PC_BAUD - BOARD_APB1_HZ / PC_BRR)
    * 50u <= BOARD_PC_BAUD && PC_BRR >= 16u ? 1 : -1];

static void usart_init(uint32_t usart, uint32_t clock_hz, uint32_t baud, int interrupts)
{
    USART_BRR(usart) = (clock_hz + baud / 2u) / baud;   /* oversampling by 16 */
    USART_CR1(usart) = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE |
                       (interrupts ? USART_CR1_RXNEIE : 0u);
}

static void peripherals_init(void)
{
    RCC_AHB1ENR |= RCC_AHB1ENR_GPIOA | RCC_AHB1ENR_GPIOB | RCC_AHB1ENR_GPIOC;
    RCC_APB1ENR |= RCC_APB1ENR_TIM2 | RCC_APB1ENR_TIM3 | RCC_APB1ENR_TIM5 |
                   RCC_APB1ENR_USART2;
    RCC_APB2ENR |= RCC_APB2ENR_USART1 | RCC_APB2ENR_ADC1 | RCC_APB2ENR_SPI1;
    /* the drives off before any pin drives them */
    pin_write(GPIOA_BASE, 8, 0);
    pin_mode(GPIOA_BASE, 8, GPIO_MODE_OUTPUT, 0);          /* ESCON enable */
    pin_mode(GPIOA_BASE, 2, GPIO_MODE_AF, 7);              /* USART2: the PC */
    pin_mode(GPIOA_BASE, 3, GPIO_MODE_AF, 7);
    pin_mode(GPIOA_BASE, 9, GPIO_MODE_AF, 7);              /* USART1: the hip's drive */
    pin_mode(GPIOA_BASE, 10, GPIO_MODE_AF, 7);
    pin_mode(GPIOA_BASE, 5, GPIO_MODE_AF, 5);              /* SPI1: the encoders */
    pin_mode(GPIOA_BASE, 6, GPIO_MODE_AF, 5);
    pin_mode(GPIOA_BASE, 7, GPIO_MODE_AF, 5);
    pin_write(GPIOB_BASE, 6, 1);
    pin_write(GPIOC_BASE, 7, 1);
    pin_mode(GPIOB_BASE, 6, GPIO_MODE_OUTPUT, 0);          /* θ1's chip select */
    pin_mode(GPIOC_BASE, 7, GPIO_MODE_OUTPUT, 0);          /* θ2's chip select */
    pin_mode(GPIOA_BASE, 0, GPIO_MODE_ANALOG, 0);          /* the hip's potentiometer */
    pin_mode(GPIOB_BASE, 4, GPIO_MODE_AF, 2);              /* TIM3 CH1: the ESCON's PWM */

    usart_init(USART2_BASE, BOARD_APB1_HZ, BOARD_PC_BAUD, 1);
    usart_init(USART1_BASE, BOARD_APB2_HZ, BOARD_HIP_BAUD, 0);
    SPI_CR1(SPI1_BASE) = SPI_CR1_CPHA | SPI_CR1_MSTR | SPI_CR1_BR_DIV16 | SPI_CR1_SSI |
                         SPI_CR1_SSM | SPI_CR1_DFF;
    SPI_CR1(SPI1_BASE) |= SPI_CR1_SPE;
    ADC_CCR = ADC_CCR_ADCPRE_DIV4;         /* 21 MHz */
    ADC_SMPR2 = 4u;                        /* channel 0: 84 cycles */
    ADC_SQR1 = 0u;                         /* one conversion */
    ADC_SQR3 = 0u;                         /* of channel 0 */
    ADC_CR2 = ADC_CR2_ADON;

    /* TIM3: the ESCON's PWM at 5 kHz from the timer clock (84 MHz), 50 % (no torque) */
    TIM_PSC(TIM3_BASE) = 0u;
    TIM_ARR(TIM3_BASE) = timer_clock_hz() / BOARD_PWM_HZ - 1u;
    TIM_CCR1(TIM3_BASE) = fwfr_escon_compare(0, BOARD_KNEE_FULL_SCALE,
                                             timer_clock_hz() / BOARD_PWM_HZ);
    TIM_CCMR1(TIM3_BASE) = TIM_CCMR1_OC1M_PWM1 | TIM_CCMR1_OC1PE;
    TIM_CCER(TIM3_BASE) = TIM_CCER_CC1E;
    TIM_EGR(TIM3_BASE) = TIM_EGR_UG;
    TIM_CR1(TIM3_BASE) = TIM_CR1_ARPE | TIM_CR1_CEN;
    /* TIM5: the free-running µs clock */
    TIM_PSC(TIM5_BASE) = timer_clock_hz() / 1000000u - 1u;
    TIM_ARR(TIM5_BASE) = 0xFFFFFFFFu;
    TIM_EGR(TIM5_BASE) = TIM_EGR_UG;
    TIM_CR1(TIM5_BASE) = TIM_CR1_CEN;
    cycle_counter_start();   /* for the cycle's time */
#ifdef FWFR_PIL
    pil_link_init(timer_clock_hz());
#endif
}

static void cycle_timer_start(uint16_t period_us)
{
    cycle_timer_period(period_us);
    TIM_EGR(TIM2_BASE) = TIM_EGR_UG;
    TIM_SR(TIM2_BASE) = 0u;
    TIM_DIER(TIM2_BASE) = TIM_DIER_UIE;
    NVIC_ISER(IRQ_TIM2 / 32u) = 1u << (IRQ_TIM2 % 32u);
    NVIC_ISER(IRQ_USART2 / 32u) = 1u << (IRQ_USART2 % 32u);
    TIM_CR1(TIM2_BASE) = TIM_CR1_CEN;
}

/* --- interrupts ---------------------------------------------------------------------- */
void TIM2_IRQHandler(void)
{
    TIM_SR(TIM2_BASE) = 0u;
    cycle_due = 1;
}

void USART2_IRQHandler(void)
{
    uint32_t status = USART_SR(USART2_BASE);
    uint8_t byte;
    if (status & (USART_SR_RXNE | USART_SR_ORE))   /* reading DR clears both */
        (void)ring_put(&rx, (uint8_t)USART_DR(USART2_BASE));
    if ((USART_CR1(USART2_BASE) & USART_CR1_TXEIE) && (status & USART_SR_TXE)) {
        if (ring_get(&tx, &byte)) {
            USART_DR(USART2_BASE) = byte;
            pc_tx_interrupt();
        } else {
            USART_CR1(USART2_BASE) &= ~USART_CR1_TXEIE;
        }
    }
}

/* --- the HAL of the firmware core ---------------------------------------------------- */
/* the angle of one AS5047: ask for ANGLECOM, then clock the answer out with a NOP */
static int read_as5047(unsigned encoder, uint16_t *angle)
{
    (void)encoder_frame(encoder, FWFR_AS5047_READ_ANGLE);
    return fwfr_as5047_angle(encoder_frame(encoder, FWFR_AS5047_NOP), angle);
}

static int hal_read_encoders(void *context, uint16_t *theta1, uint16_t *theta2)
{
    int first = read_as5047(0, theta1);
    int second = read_as5047(1, theta2);
    (void)context;
    return first != FWFR_AS5047_OK || second != FWFR_AS5047_OK;   /* STATE's flag */
}

static uint16_t hal_read_hip(void *context)
{
    (void)context;
    return hip_adc();
}

static void hal_set_torques(void *context, int16_t knee, int16_t hip, int enabled)
{
    uint8_t command[2];
    size_t length = fwfr_jrk_command(hip, BOARD_HIP_FULL_SCALE, enabled, command);
    uint32_t period = TIM_ARR(TIM3_BASE) + 1u;
    (void)context;
    escon_write(fwfr_escon_compare(enabled ? knee : 0, BOARD_KNEE_FULL_SCALE, period), period,
                enabled);
    hip_drive_write(command, length);
}

static void hal_uart_write(void *context, const uint8_t *bytes, size_t n)
{
    size_t i;
    (void)context;
    for (i = 0; i < n; ++i)
        (void)ring_put(&tx, bytes[i]);   /* a full ring drops bytes: counted by the PC */
    USART_CR1(USART2_BASE) |= USART_CR1_TXEIE;
    pc_tx_interrupt();
}

static uint32_t hal_micros(void *context)
{
    (void)context;
    return TIM_CNT(TIM5_BASE);
}

int main(void)
{
    static const fwfr_hal hal = {0, hal_read_encoders, hal_read_hip, hal_set_torques,
                                 hal_uart_write, hal_micros};
    fwfr_config config = fwfr_default_config();
    uint8_t byte;
    clock_init();
    peripherals_init();
    hal_set_torques(0, 0, 0, 0);
    fwfr_fw_init(&firmware, &hal, &config);
    cycle_timer_start(config.period_us);
    for (;;) {
        /* sleep until an interrupt has work for the loop; with interrupts masked, one that
         * comes between the test and WFI still ends the sleep (it stays pending) */
        __asm volatile("cpsid i" ::: "memory");
        if (!cycle_due && rx.tail == rx.head)
            __asm volatile("wfi");
        __asm volatile("cpsie i" ::: "memory");
        while (ring_get(&rx, &byte))
            fwfr_fw_receive(&firmware, &byte, 1);
        if (cycle_due) {
            uint32_t start = cycle_counter(), spent;
            cycle_due = 0;
            fwfr_fw_cycle(&firmware);
            spent = cycles_since(start);
            if (spent > fwfr_cycle_max)
                fwfr_cycle_max = spent;
#ifdef FWFR_PIL
            /* the plant side reports it, less its own waits, and keys its truth by the
             * cycle's sample (the core counts it up at the cycle's end) */
            pil_cycle_cost(spent, (uint16_t)(firmware.sample - 1u));
#endif
        }
    }
}
