/* Cortex-M4 start-up: vector table, .data copy, .bss zero, FPU on, main(). */
#include <stdint.h>

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
int main(void);

void Reset_Handler(void);
void Default_Handler(void);
void NMI_Handler(void) __attribute__((weak, alias("Default_Handler")));
void HardFault_Handler(void) __attribute__((weak, alias("Default_Handler")));
void SVC_Handler(void) __attribute__((weak, alias("Default_Handler")));
void PendSV_Handler(void) __attribute__((weak, alias("Default_Handler")));
void SysTick_Handler(void) __attribute__((weak, alias("Default_Handler")));
void UART0_IRQHandler(void) __attribute__((weak, alias("Default_Handler")));

/* Only as many peripheral vectors as the firmware enables (up to UARTE0, IRQ 2): the nRF52833
 * has 48, but a vector is only fetched for an enabled interrupt, and 180 bytes of flash count. */
#define NAVHD_IRQS 3

__attribute__((section(".isr_vector"), used))
void (*const navhd_vectors[16 + NAVHD_IRQS])(void) = {
    (void (*)(void))(&_estack),
    Reset_Handler,
    NMI_Handler,
    HardFault_Handler,
    Default_Handler, /* MemManage */
    Default_Handler, /* BusFault */
    Default_Handler, /* UsageFault */
    0, 0, 0, 0,
    SVC_Handler,
    Default_Handler, /* DebugMon */
    0,
    PendSV_Handler,
    SysTick_Handler,
    Default_Handler, /* IRQ 0 POWER_CLOCK */
    Default_Handler, /* IRQ 1 RADIO */
    UART0_IRQHandler, /* IRQ 2 UARTE0_UART0 */
};

void Reset_Handler(void)
{
    uint32_t *src = &_sidata;
    for (uint32_t *dst = &_sdata; dst < &_edata;) *dst++ = *src++;
    for (uint32_t *dst = &_sbss; dst < &_ebss;) *dst++ = 0;
    /* CP10 and CP11 full access: the loop converts ranges and scores with the FPU. */
    *(volatile uint32_t *)0xE000ED88u |= 0xFu << 20;
    /* "memory": a compiler barrier too. In the LTO build main is inlined here, and to GCC the
     * loops above write only _sdata and _sbss, so nothing else tells it that main's reads and
     * writes of .data and .bss must come after them. */
    __asm volatile("dsb\n\tisb" ::: "memory");
    (void)main();
    for (;;) {
    }
}

void Default_Handler(void)
{
    for (;;) {
    }
}
