/*
 * startup.c - Cortex-M4F reset and vector table without a vendor library: initial stack
 * pointer, Reset_Handler (FPU on, .data copied from flash, .bss zeroed, main), the 16 system
 * exceptions and RATFW_PORT_N_IRQ device interrupts, all weak aliases of Default_Handler so
 * that a board overrides the ones it uses (e.g. its UART and timer handlers).
 */
#include <stdint.h>

#ifndef RATFW_PORT_N_IRQ
#define RATFW_PORT_N_IRQ 82 /* STM32F4-class; the table only needs to cover the IRQs used */
#endif

/* from the linker script */
extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;

int main(void);
void Reset_Handler(void);
void Default_Handler(void);

#define RATFW_ALIAS __attribute__((weak, alias("Default_Handler")))
void NMI_Handler(void) RATFW_ALIAS;
void HardFault_Handler(void) RATFW_ALIAS;
void MemManage_Handler(void) RATFW_ALIAS;
void BusFault_Handler(void) RATFW_ALIAS;
void UsageFault_Handler(void) RATFW_ALIAS;
void SVC_Handler(void) RATFW_ALIAS;
void DebugMon_Handler(void) RATFW_ALIAS;
void PendSV_Handler(void) RATFW_ALIAS;
void SysTick_Handler(void) RATFW_ALIAS;
void IRQ_Handler(void) RATFW_ALIAS; /* every device interrupt, until a board replaces the table */

typedef union ratfw_vector {
    void (*handler)(void);
    const uint32_t *stack;
} ratfw_vector_t;

__attribute__((section(".isr_vector"), used)) const ratfw_vector_t g_vectors[16 +
                                                                             RATFW_PORT_N_IRQ] = {
    {.stack = &_estack},          {.handler = Reset_Handler},    {.handler = NMI_Handler},
    {.handler = HardFault_Handler}, {.handler = MemManage_Handler}, {.handler = BusFault_Handler},
    {.handler = UsageFault_Handler}, {.handler = 0},             {.handler = 0},
    {.handler = 0},               {.handler = 0},                {.handler = SVC_Handler},
    {.handler = DebugMon_Handler}, {.handler = 0},               {.handler = PendSV_Handler},
    {.handler = SysTick_Handler},
#define RATFW_IRQ4 {.handler = IRQ_Handler}, {.handler = IRQ_Handler}, {.handler = IRQ_Handler}, \
                   {.handler = IRQ_Handler}
    RATFW_IRQ4, RATFW_IRQ4, RATFW_IRQ4, RATFW_IRQ4, RATFW_IRQ4, RATFW_IRQ4, RATFW_IRQ4,
    RATFW_IRQ4, RATFW_IRQ4, RATFW_IRQ4, RATFW_IRQ4, RATFW_IRQ4, RATFW_IRQ4, RATFW_IRQ4,
    RATFW_IRQ4, RATFW_IRQ4, RATFW_IRQ4, RATFW_IRQ4, RATFW_IRQ4, RATFW_IRQ4,
    {.handler = IRQ_Handler}, {.handler = IRQ_Handler}
#undef RATFW_IRQ4
};
typedef char ratfw_vectors_sized[sizeof g_vectors / sizeof g_vectors[0] == 16 + 82 ? 1 : -1];

void Reset_Handler(void)
{
    volatile uint32_t *cpacr = (volatile uint32_t *)0xE000ED88u;
    uint32_t *src = &_sidata;
    uint32_t *dst;
    *cpacr |= 0xFu << 20; /* CP10, CP11 full access: the FPU, before any float code */
    __asm__ volatile("dsb\n\tisb" ::: "memory");
    for (dst = &_sdata; dst < &_edata;) {
        *dst++ = *src++;
    }
    for (dst = &_sbss; dst < &_ebss;) {
        *dst++ = 0u;
    }
    (void)main();
    for (;;) {
    }
}

void Default_Handler(void)
{
    for (;;) { /* an unexpected interrupt or fault: stop here (watchdog-free hang; debug) */
    }
}
