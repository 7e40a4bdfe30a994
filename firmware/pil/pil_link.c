/* The PIL image's link to the plant: USART3, polled (pil_link.h). */
#include "pil_link.h"

#include "stm32f446.h"

#define TIM5_BASE_COUNT TIM_CNT(TIM5_BASE)   /* the image's µs clock (board.c) */

static uint32_t waited;   /* SysTick ticks spent waiting for answers in this cycle */

void pil_link_init(uint32_t timer_hz)
{
    (void)timer_hz;   /* QEMU's USART does not model the baud rate */
    USART_CR1(USART3_BASE) = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE;
}

static void put(uint8_t byte)
{
    while (!(USART_SR(USART3_BASE) & USART_SR_TXE)) {
    }
    USART_DR(USART3_BASE) = byte;
}

static void put_u32(uint32_t value)
{
    unsigned i;
    for (i = 0; i < 4; ++i)
        put((uint8_t)(value >> (8 * i)));
}

/* the plant's answer (u16 LE), or `otherwise` when it does not come in time */
static uint16_t answer(uint16_t otherwise)
{
    uint8_t bytes[2];
    unsigned got = 0;
    uint32_t start = TIM5_BASE_COUNT, ticks = SYST_CVR;
    while (got < 2) {
        if (USART_SR(USART3_BASE) & USART_SR_RXNE) {
            bytes[got++] = (uint8_t)USART_DR(USART3_BASE);
        } else if (TIM5_BASE_COUNT - start > PIL_ANSWER_TIMEOUT_US) {
            waited += (ticks - SYST_CVR) & 0x00FFFFFFu;
            return otherwise;
        }
    }
    waited += (ticks - SYST_CVR) & 0x00FFFFFFu;
    return (uint16_t)(bytes[0] | (bytes[1] << 8));
}

uint16_t pil_encoder_frame(unsigned encoder, uint16_t out)
{
    put('S');
    put((uint8_t)encoder);
    put((uint8_t)out);
    put((uint8_t)(out >> 8));
    return answer(0xFFFFu);   /* even parity, the error flag set: an encoder error */
}

uint16_t pil_hip_adc(void)
{
    put('A');
    return answer(0u);   /* the rail: the PC flags the reading out of range */
}

void pil_escon(uint32_t compare, uint32_t period, int enabled)
{
    put('E');
    put_u32(compare);
    put_u32(period);
    put(enabled ? 1u : 0u);
}

void pil_hip_drive(const uint8_t *bytes, size_t n)
{
    size_t i;
    put('H');
    put((uint8_t)n);
    for (i = 0; i < n; ++i)
        put(bytes[i]);
}

void pil_cycle_cost(uint32_t ticks, uint16_t sample)
{
    put('C');
    put_u32(ticks);
    put_u32(waited);
    put((uint8_t)sample);
    put((uint8_t)(sample >> 8));
    waited = 0;
}
