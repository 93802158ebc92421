#include "navhd/crc32.h"

/* Bit at a time, no table: 64 bytes of flash saved against a nibble table, at ~8 cycles a bit
 * (a 5.4 kB model blob in ~3 ms at 64 MHz; a 60-byte frame in ~4 us). The link runs at
 * serial speed (~87 us a byte at 115200), so flash matters more than speed here. */
uint32_t navhd_crc32_update(uint32_t crc, const uint8_t *data, size_t len)
{
    crc = ~crc;
    for (size_t i = 0; i < len; ++i) {
        crc ^= data[i];
        for (unsigned bit = 0; bit < 8u; ++bit) crc = (crc >> 1) ^ (0xEDB88320u & -(crc & 1u));
    }
    return ~crc;
}
