/* cortex_m4.ld - memory map of an STM32F4-class Cortex-M4F (512 KiB flash at 0x08000000,
 * 128 KiB SRAM at 0x20000000); change MEMORY for another part.  A minimum of
 * RATFW_STACK_SIZE bytes of RAM is kept for the stack (checked at link time). */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 512K
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
}

RATFW_STACK_SIZE = 4K;
_estack = ORIGIN(RAM) + LENGTH(RAM);

SECTIONS
{
    .isr_vector : { KEEP(*(.isr_vector)) } > FLASH
    .text : {
        KEEP(*(.text.ratfw_port_*_isr)) /* entry points for the board's interrupt handlers */
        *(.text .text.*)
        *(.rodata .rodata.*)
        . = ALIGN(4);
    } > FLASH
    .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH
    _sidata = LOADADDR(.data);
    .data : {
        _sdata = .;
        *(.data .data.*)
        . = ALIGN(4);
        _edata = .;
    } > RAM AT > FLASH
    .bss (NOLOAD) : {
        _sbss = .;
        *(.bss .bss.*)
        *(COMMON)
        . = ALIGN(4);
        _ebss = .;
    } > RAM
    .stack_reserve (NOLOAD) : {
        . = ALIGN(8);
        . = . + RATFW_STACK_SIZE;
    } > RAM
}
ASSERT(_ebss + RATFW_STACK_SIZE <= _estack, "not enough RAM for .bss and the stack")
