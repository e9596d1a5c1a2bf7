/* AUTOSAR E2E profile 5: CRC-16/CCITT-FALSE over the payload and the data id, 8-bit counter. */
#include "e2e_p5.h"

static uint16_t crc16_ccitt_update(uint16_t crc, uint8_t byte)
{
    crc ^= (uint16_t)((uint16_t)byte << 8);
    for (int bit = 0; bit < 8; bit++) {
        crc = (crc & 0x8000u) ? (uint16_t)((crc << 1) ^ 0x1021u) : (uint16_t)(crc << 1);
    }
    return crc;
}

uint16_t e2e_p5_crc(const uint8_t *payload, size_t length, uint16_t data_id)
{
    uint16_t crc = 0xFFFFu;
    for (size_t i = 2; i < length; i++) {
        crc = crc16_ccitt_update(crc, payload[i]);
    }
    crc = crc16_ccitt_update(crc, (uint8_t)(data_id & 0xFFu));
    return crc16_ccitt_update(crc, (uint8_t)(data_id >> 8));
}

void e2e_p5_protect(uint8_t *payload, size_t length, uint16_t data_id, uint8_t counter)
{
    payload[2] = counter;
    uint16_t crc = e2e_p5_crc(payload, length, data_id);
    payload[0] = (uint8_t)(crc & 0xFFu);
    payload[1] = (uint8_t)(crc >> 8);
}

bool e2e_p5_check(const uint8_t *payload, size_t length, uint16_t data_id)
{
    if (length < 3) {
        return false;
    }
    uint16_t stored = (uint16_t)(payload[0] | ((uint16_t)payload[1] << 8));
    return stored == e2e_p5_crc(payload, length, data_id);
}

void e2e_p5_monitor_reset(struct e2e_p5_monitor *monitor)
{
    monitor->seen = false;
    monitor->last = 0;
}

int e2e_p5_monitor_check(struct e2e_p5_monitor *monitor, uint8_t counter)
{
    if (!monitor->seen) {
        monitor->seen = true;
        monitor->last = counter;
        return 0;
    }
    uint8_t delta = (uint8_t)(counter - monitor->last); /* modulo 256 */
    if (delta == 0) {
        return -1;
    }
    monitor->last = counter;
    return (int)delta - 1;
}
