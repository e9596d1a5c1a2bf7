/* AUTOSAR E2E profile 5 as the bus contract uses it (see docs/controller-contract.md).
 *
 * Layout: CRC-16 in bytes 0-1 (low byte first), 8-bit rolling counter in byte 2, data from byte 3.
 * CRC: CRC-16/CCITT-FALSE (polynomial 0x1021, initial value 0xFFFF, no reflection, no final XOR)
 * over bytes 2 .. length-1, then over the 16-bit data id, low byte first.
 * Receiver: a repeated counter drops the frame; a skipped counter counts the gap as lost frames and
 * the frame is used; counters wrap modulo 256. Plain C99, no allocation, no I/O.
 */
#ifndef E2E_P5_H
#define E2E_P5_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Profile 5 CRC of payload[0 .. length) (bytes 0-1 are not covered) and data_id; length >= 3. */
uint16_t e2e_p5_crc(const uint8_t *payload, size_t length, uint16_t data_id);

/* Write counter into byte 2, then the CRC into bytes 0-1 (sender side). */
void e2e_p5_protect(uint8_t *payload, size_t length, uint16_t data_id, uint8_t counter);

/* True when bytes 0-1 hold the CRC of the payload. */
bool e2e_p5_check(const uint8_t *payload, size_t length, uint16_t data_id);

/* Receiver-side counter state of one frame id. Zero-initialise (or e2e_p5_monitor_reset). */
struct e2e_p5_monitor {
    bool seen;
    uint8_t last;
};

void e2e_p5_monitor_reset(struct e2e_p5_monitor *monitor);

/* -1 for a repeated counter (drop the frame; state unchanged), otherwise the number of frames lost
 * since the previous counter (0 for its successor or for the first frame); the state advances. */
int e2e_p5_monitor_check(struct e2e_p5_monitor *monitor, uint8_t counter);

#ifdef __cplusplus
}
#endif

#endif
