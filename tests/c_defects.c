/* Deliberate defects for the conformance tests (tests/test_check_controller.py), linked into the C example
 * controller in place of buscontract/c's e2e_p5_protect, which tests/_c_build.py compiles renamed to
 * e2e_p5_protect_real: the controller then sends what a broken one sends. Exactly one DEFECT_ is defined. */
#include "e2e_p5.h"

void e2e_p5_protect_real(uint8_t *payload, size_t length, uint16_t data_id, uint8_t counter);

void e2e_p5_protect(uint8_t *payload, size_t length, uint16_t data_id, uint8_t counter)
{
#if defined(DEFECT_CRC_SWAPPED_ID) /* the data id high byte first */
    e2e_p5_protect_real(payload, length, (uint16_t)((data_id << 8) | (data_id >> 8)), counter);
#elif defined(DEFECT_FROZEN_COUNTER) /* the counter never advances */
    (void)counter;
    e2e_p5_protect_real(payload, length, data_id, 0);
#else
#error "define one DEFECT_..."
#endif
}
