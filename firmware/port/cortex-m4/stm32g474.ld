/* stm32g474.ld — STM32G474xE-class MCU: 512 KiB flash at 0x08000000, 128 KiB SRAM at
 * 0x20000000 (SRAM1 80 KiB + SRAM2 16 KiB contiguous, CCM SRAM 32 KiB aliased at 0x20018000). */
MEMORY
{
    FLASH (rx)  : ORIGIN = 0x08000000, LENGTH = 512K
    RAM   (rwx) : ORIGIN = 0x20000000, LENGTH = 128K
}
_stack_size = 0x1000;
INCLUDE sections.ld
