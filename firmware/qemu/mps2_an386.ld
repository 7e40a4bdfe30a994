/* mps2-an386 (QEMU): code in SSRAM1 at 0, data in SSRAM2/3 at 0x2000 0000, 4 MiB each */
ENTRY(Reset_Handler)

MEMORY
{
    CODE (rx) : ORIGIN = 0x00000000, LENGTH = 4M
    RAM (rwx) : ORIGIN = 0x20000000, LENGTH = 4M
}

_estack = ORIGIN(RAM) + LENGTH(RAM);

SECTIONS
{
    .isr_vector : { KEEP(*(.isr_vector)) } > CODE
    .text : { *(.text*) *(.rodata*) . = ALIGN(4); } > CODE
    .ARM.extab : { *(.ARM.extab*) } > CODE
    .ARM.exidx : { *(.ARM.exidx*) } > CODE
    .init_array : { __init_array_start = .; KEEP(*(.init_array*)); __init_array_end = .; } > CODE
    _sidata = LOADADDR(.data);
    .data : { _sdata = .; *(.data*) . = ALIGN(4); _edata = .; } > RAM AT > CODE
    .bss (NOLOAD) : { _sbss = .; __bss_start__ = .; *(.bss*) *(COMMON) . = ALIGN(8);
                      _ebss = .; __bss_end__ = .; } > RAM
    end = .;    /* the heap (newlib's sbrk) from here up to the stack */
}
