/*
 * The firmware core's host tests (firmware/test/test_firmware.c) bare-metal on a
 * Cortex-M4F: QEMU's mps2-an386 (Arm's MPS2 board with the AN386 Cortex-M4 image). The
 * test reads the shared vectors and writes its report through semihosting (newlib's
 * rdimon); the arguments are fixed here, for the vectors file and a fuzz of 200 000 frames
 * (10^6 on the host).
 */
#include <stdint.h>
#include <stdlib.h>

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
extern void initialise_monitor_handles(void);
int main(int argc, char **argv);
void Reset_Handler(void);
void Fault_Handler(void);

void Fault_Handler(void)
{
    exit(3);
}

/* newlib's exit() runs the .fini functions through _fini, which the C runtime's start
 * files would give (left out: this file is the start) */
void _init(void);
void _fini(void);
void _init(void)
{
}
void _fini(void)
{
}

void Reset_Handler(void)
{
    static char program[] = "test_firmware", vectors[] = FWFR_VECTORS, frames[] = "200000";
    static char *argv[] = {program, vectors, frames, 0};
    uint32_t *from = &_sidata, *to = &_sdata;
    while (to < &_edata)
        *to++ = *from++;
    for (to = &_sbss; to < &_ebss; ++to)
        *to = 0;
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20;   /* the FPU */
    __asm volatile("dsb\n\tisb");
    initialise_monitor_handles();
    exit(main(3, argv));
}

typedef void (*handler)(void);

__attribute__((section(".isr_vector"), used)) const struct {
    uint32_t *stack;
    handler system[15];
} fwfr_qemu_vectors = {
    &_estack,
    {Reset_Handler, Fault_Handler, Fault_Handler, Fault_Handler, Fault_Handler, Fault_Handler,
     0, 0, 0, 0, Fault_Handler, Fault_Handler, 0, Fault_Handler, Fault_Handler},
};
