/* Flat entry points over buscontract/c for tests/test_c_codec.py (loaded with ctypes). */
#include <string.h>

#include "e2e_p5.h"
#include "rotor_frames.h"

static int out_bytes(int rc, const struct rotor_can_frame *tx, uint8_t *out)
{
    if (rc == 0) {
        memcpy(out, tx->data, tx->length);
    }
    return rc;
}

int h_encode_measurement(uint32_t index, double u1, double u2, double speed, uint16_t session, uint8_t counter,
                         uint8_t *out)
{
    struct rotor_measurement m = {index, {u1, u2}, speed, session};
    struct rotor_can_frame tx;
    return out_bytes(rotor_encode_measurement(&m, counter, &tx), &tx, out);
}

int h_encode_command(uint32_t index, double f1, double f2, int s1, int s2, int failsafe, uint16_t session,
                     uint8_t counter, uint8_t *out)
{
    struct rotor_command c = {index, {f1, f2}, {s1 != 0, s2 != 0}, failsafe != 0, session};
    struct rotor_can_frame tx;
    return out_bytes(rotor_encode_command(&c, counter, &tx), &tx, out);
}

int h_encode_plant_status(int state, double rate, uint32_t index, uint16_t session, uint8_t version, int pair,
                          uint8_t counter, uint8_t *out)
{
    struct rotor_plant_status s = {(uint8_t)state, rate, index, session, version, pair != 0};
    struct rotor_can_frame tx;
    return out_bytes(rotor_encode_plant_status(&s, counter, &tx), &tx, out);
}

/* counts[13] in the order of struct rotor_controller_status */
int h_encode_controller_status(int state, int mode, const uint32_t *counts, double duty1, double duty2,
                               uint16_t session, uint8_t version, uint8_t counter, uint8_t *out)
{
    struct rotor_controller_status s;
    memset(&s, 0, sizeof s);
    s.state = (uint8_t)state;
    s.mode = (uint8_t)mode;
    uint32_t *fields[13] = {&s.frames_received, &s.frames_sent, &s.rejected_dlc, &s.rejected_id,
                            &s.rejected_crc, &s.rejected_counter, &s.rejected_format, &s.lost_frames,
                            &s.deadline_misses, &s.watchdog_trips, &s.last_sample_index, &s.frames_ignored,
                            &s.control_samples};
    for (int i = 0; i < 13; i++) {
        *fields[i] = counts[i];
    }
    s.saturation_duty[0] = duty1;
    s.saturation_duty[1] = duty2;
    s.session = session;
    s.contract_version = version;
    struct rotor_can_frame tx;
    return out_bytes(rotor_encode_controller_status(&s, counter, &tx), &tx, out);
}

int h_decode_measurement(const uint8_t *data, uint32_t *index, double *values /* u1, u2, speed */,
                         uint16_t *session)
{
    struct rotor_measurement m;
    int rc = (int)rotor_decode_measurement(data, &m);
    *index = m.sample_index;
    *session = m.session;
    values[0] = m.u_yf[0];
    values[1] = m.u_yf[1];
    values[2] = m.shaft_speed;
    return rc;
}

int h_decode_command(const uint8_t *data, uint32_t *index, double *force, int *flags /* s1, s2, failsafe */,
                     uint16_t *session)
{
    struct rotor_command c;
    int rc = (int)rotor_decode_command(data, &c);
    *index = c.sample_index;
    *session = c.session;
    force[0] = c.force[0];
    force[1] = c.force[1];
    flags[0] = c.saturated[0];
    flags[1] = c.saturated[1];
    flags[2] = c.failsafe;
    return rc;
}

int h_decode_plant_status(const uint8_t *data, int *state, double *rate, uint32_t *index,
                          int *session_version_pair)
{
    struct rotor_plant_status s;
    int rc = (int)rotor_decode_plant_status(data, &s);
    session_version_pair[0] = s.session;
    session_version_pair[1] = s.contract_version;
    session_version_pair[2] = s.pair_request;
    *state = s.state;
    *rate = s.sample_rate;
    *index = s.sample_index;
    return rc;
}

int h_decode_controller_status(const uint8_t *data, int *state_mode, uint32_t *counts, double *duty,
                               int *session_version)
{
    struct rotor_controller_status s;
    int rc = (int)rotor_decode_controller_status(data, &s);
    session_version[0] = s.session;
    session_version[1] = s.contract_version;
    state_mode[0] = s.state;
    state_mode[1] = s.mode;
    const uint32_t fields[13] = {s.frames_received, s.frames_sent, s.rejected_dlc, s.rejected_id,
                                 s.rejected_crc, s.rejected_counter, s.rejected_format, s.lost_frames,
                                 s.deadline_misses, s.watchdog_trips, s.last_sample_index, s.frames_ignored,
                                 s.control_samples};
    memcpy(counts, fields, sizeof fields);
    duty[0] = s.saturation_duty[0];
    duty[1] = s.saturation_duty[1];
    return rc;
}

/* Receive-side checks of one frame: returns enum rotor_reject, *frame the table index. */
int h_validate(uint32_t id, int extended, int remote, int fd, const uint8_t *data, uint8_t length, int *frame)
{
    struct rotor_can_frame rx;
    memset(&rx, 0, sizeof rx);
    rx.id = id;
    rx.extended = extended != 0;
    rx.remote = remote != 0;
    rx.fd = fd != 0;
    rx.length = length;
    memcpy(rx.data, data, length);
    return (int)rotor_validate(&rx, frame);
}

/* Feeds counters[0..n) to one monitor; results[i] = e2e_p5_monitor_check. */
void h_monitor(const uint8_t *counters, int n, int *results)
{
    struct e2e_p5_monitor mon;
    e2e_p5_monitor_reset(&mon);
    for (int i = 0; i < n; i++) {
        results[i] = e2e_p5_monitor_check(&mon, counters[i]);
    }
}
