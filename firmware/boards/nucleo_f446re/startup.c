/*
 * Reset and the vector table of the STM32F446RE: copy .data, clear .bss, turn the FPU on,
 * then main(). The faults go to Default_Handler, which stops there: the PC side then
 * sees a silent board, and the drives' enable lines are low from reset.
 */
#include <stdint.h>

#include "stm32f446.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);
void Reset_Handler(void);
void Default_Handler(void);
void TIM2_IRQHandler(void);
void USART2_IRQHandler(void);

void Default_Handler(void)
{
    for (;;) {
    }
}

void Reset_Handler(void)
{
    uint32_t *from = &_sidata, *to = &_sdata;
    while (to < &_edata)
        *to++ = *from++;
    for (to = &_sbss; to < &_ebss; ++to)
        *to = 0;
    SCB_CPACR |= 0xFu << 20;   /* CP10 and CP11: the FPU, full access */
    __asm volatile("dsb\n\tisb");
    main();
    for (;;) {
    }
}

typedef void (*handler)(void);

typedef struct {
    uint32_t *stack;
    handler system[15];   /* reset .. SysTick */
    handler irq[97];      /* the interrupts of RM0390 */
} vector_table;

/* the interrupts this port does not enable are 0: one that fired would fault, and the
 * fault handler stops the board */
__attribute__((section(".isr_vector"), used)) const vector_table fwfr_vectors = {
    &_estack,
    {Reset_Handler, Default_Handler, Default_Handler, Default_Handler, Default_Handler,
     Default_Handler, 0, 0, 0, 0, Default_Handler, Default_Handler, 0, Default_Handler,
     Default_Handler},
    {[IRQ_TIM2] = TIM2_IRQHandler, [IRQ_USART2] = USART2_IRQHandler},
};
