/* The contract's frames in physical units over the generated codec (rotor_dbc.c). */
#include "rotor_frames.h"

#include <math.h>
#include <string.h>

#include "e2e_p5.h"

#define FRAME(NAME, ID, LEN, DATA_ID, SENDER, CYCLE) {NAME, ID, LEN, DATA_ID, SENDER, CYCLE}

const struct rotor_frame_info rotor_frame_table[ROTOR_FRAME_COUNT] = {
    FRAME("PlantMeasurement", ROTOR_PLANT_MEASUREMENT_FRAME_ID, ROTOR_PLANT_MEASUREMENT_LENGTH,
          ROTOR_PLANT_MEASUREMENT_E2E_DATA_ID, ROTOR_NODE_PLANT, 0u),
    FRAME("PlantStatus", ROTOR_PLANT_STATUS_FRAME_ID, ROTOR_PLANT_STATUS_LENGTH, ROTOR_PLANT_STATUS_E2E_DATA_ID,
          ROTOR_NODE_PLANT, ROTOR_PLANT_STATUS_CYCLE_TIME_MS),
    FRAME("ActuatorCommand", ROTOR_ACTUATOR_COMMAND_FRAME_ID, ROTOR_ACTUATOR_COMMAND_LENGTH,
          ROTOR_ACTUATOR_COMMAND_E2E_DATA_ID, ROTOR_NODE_CTRL, 0u),
    FRAME("ControllerStatus", ROTOR_CONTROLLER_STATUS_FRAME_ID, ROTOR_CONTROLLER_STATUS_LENGTH,
          ROTOR_CONTROLLER_STATUS_E2E_DATA_ID, ROTOR_NODE_CTRL, ROTOR_CONTROLLER_STATUS_CYCLE_TIME_MS),
};

const char *const rotor_reject_name[ROTOR_REJECT_COUNT] = {"accepted", "dlc", "unknown_id", "crc", "counter",
                                                           "format"};

int rotor_frame_of_id(uint32_t id)
{
    for (int i = 0; i < ROTOR_FRAME_COUNT; i++) {
        if (rotor_frame_table[i].id == id) {
            return i;
        }
    }
    return -1;
}

enum rotor_reject rotor_validate(const struct rotor_can_frame *rx, int *frame)
{
    *frame = -1;
    if (rx->error || rx->remote) {
        return ROTOR_REJECT_FORMAT;
    }
    int index = rx->extended ? -1 : rotor_frame_of_id(rx->id);
    if (index < 0) {
        return ROTOR_REJECT_UNKNOWN_ID;
    }
    *frame = index;
    const struct rotor_frame_info *info = &rotor_frame_table[index];
    if (rx->length != info->length) {
        return ROTOR_REJECT_DLC;
    }
    if (!rx->fd) { /* every contract frame is CAN FD */
        return ROTOR_REJECT_FORMAT;
    }
    if (!e2e_p5_check(rx->data, rx->length, info->data_id)) {
        return ROTOR_REJECT_CRC;
    }
    return ROTOR_ACCEPT;
}

void rotor_frame_init(struct rotor_can_frame *tx, enum rotor_frame frame)
{
    memset(tx, 0, sizeof *tx);
    tx->id = rotor_frame_table[frame].id;
    tx->fd = true;
    tx->brs = true;
    tx->length = rotor_frame_table[frame].length;
}

/* ------------------------------------------------------------------ scaling */

static bool in_range(double value, double lo, double hi)
{
    return value >= lo && value <= hi; /* false for NaN */
}

/* The raw integer of a physical value: round half to even, as Python's round(). */
static int64_t to_raw(double value, double scale, double offset)
{
    return (int64_t)rint((value - offset) / scale);
}

static double to_phys(int64_t raw, double scale, double offset)
{
    return (double)raw * scale + offset;
}

#define CHECK(MSG, SIG, VALUE)                                                                 \
    if (!in_range((VALUE), ROTOR_##MSG##_##SIG##_MIN, ROTOR_##MSG##_##SIG##_MAX)) {             \
        return -1;                                                                             \
    }
#define RAW(MSG, SIG, VALUE) to_raw((VALUE), ROTOR_##MSG##_##SIG##_SCALE, ROTOR_##MSG##_##SIG##_OFFSET)
#define PHYS(MSG, SIG, RAWVALUE) to_phys((RAWVALUE), ROTOR_##MSG##_##SIG##_SCALE, ROTOR_##MSG##_##SIG##_OFFSET)

static int finish(struct rotor_can_frame *tx, enum rotor_frame frame, int packed, uint8_t counter)
{
    if (packed != (int)rotor_frame_table[frame].length) {
        return -1;
    }
    e2e_p5_protect(tx->data, tx->length, rotor_frame_table[frame].data_id, counter);
    return 0;
}

/* ------------------------------------------------------------------ encoders */

int rotor_encode_measurement(const struct rotor_measurement *m, uint8_t counter, struct rotor_can_frame *tx)
{
    CHECK(PLANT_MEASUREMENT, UYF_BEARING1, m->u_yf[0]);
    CHECK(PLANT_MEASUREMENT, UYF_BEARING2, m->u_yf[1]);
    CHECK(PLANT_MEASUREMENT, SHAFT_SPEED, m->shaft_speed);
    struct rotor_plant_measurement_t raw = {
        .meas_crc = 0,
        .meas_counter = counter,
        .sample_index = m->sample_index,
        .uyf_bearing1 = (int32_t)RAW(PLANT_MEASUREMENT, UYF_BEARING1, m->u_yf[0]),
        .uyf_bearing2 = (int32_t)RAW(PLANT_MEASUREMENT, UYF_BEARING2, m->u_yf[1]),
        .shaft_speed = (uint16_t)RAW(PLANT_MEASUREMENT, SHAFT_SPEED, m->shaft_speed),
        .meas_session = m->session,
    };
    rotor_frame_init(tx, ROTOR_MEASUREMENT);
    return finish(tx, ROTOR_MEASUREMENT, rotor_plant_measurement_pack(tx->data, &raw, tx->length), counter);
}

int rotor_encode_command(const struct rotor_command *c, uint8_t counter, struct rotor_can_frame *tx)
{
    CHECK(ACTUATOR_COMMAND, FORCE_ACTUATOR1, c->force[0]);
    CHECK(ACTUATOR_COMMAND, FORCE_ACTUATOR2, c->force[1]);
    struct rotor_actuator_command_t raw = {
        .cmd_crc = 0,
        .cmd_counter = counter,
        .sample_index_echo = c->sample_index,
        .force_actuator1 = (int32_t)RAW(ACTUATOR_COMMAND, FORCE_ACTUATOR1, c->force[0]),
        .force_actuator2 = (int32_t)RAW(ACTUATOR_COMMAND, FORCE_ACTUATOR2, c->force[1]),
        .saturated_actuator1 = c->saturated[0] ? 1u : 0u,
        .saturated_actuator2 = c->saturated[1] ? 1u : 0u,
        .failsafe = c->failsafe ? 1u : 0u,
        .cmd_session = c->session,
    };
    rotor_frame_init(tx, ROTOR_COMMAND);
    return finish(tx, ROTOR_COMMAND, rotor_actuator_command_pack(tx->data, &raw, tx->length), counter);
}

int rotor_encode_plant_status(const struct rotor_plant_status *s, uint8_t counter, struct rotor_can_frame *tx)
{
    CHECK(PLANT_STATUS, PLANT_SAMPLE_RATE, s->sample_rate);
    if (s->state > ROTOR_PLANT_STATUS_PLANT_STATE_STOP_CHOICE) {
        return -1;
    }
    struct rotor_plant_status_t raw = {
        .plant_crc = 0,
        .plant_counter = counter,
        .plant_state = s->state,
        .plant_sample_rate = (uint32_t)RAW(PLANT_STATUS, PLANT_SAMPLE_RATE, s->sample_rate),
        .plant_sample_index = s->sample_index,
        .plant_session = s->session,
        .plant_contract_version = s->contract_version,
        .pair_request = s->pair_request ? 1u : 0u,
    };
    rotor_frame_init(tx, ROTOR_PLANT_STATUS);
    return finish(tx, ROTOR_PLANT_STATUS, rotor_plant_status_pack(tx->data, &raw, tx->length), counter);
}

int rotor_encode_controller_status(const struct rotor_controller_status *s, uint8_t counter,
                                   struct rotor_can_frame *tx)
{
    CHECK(CONTROLLER_STATUS, SATURATION_DUTY1, s->saturation_duty[0]);
    CHECK(CONTROLLER_STATUS, SATURATION_DUTY2, s->saturation_duty[1]);
    if (s->state > ROTOR_CONTROLLER_STATUS_CTRL_STATE_SHUTDOWN_CHOICE ||
        s->mode > ROTOR_CONTROLLER_STATUS_CTRL_MODE_REALTIME_CHOICE) {
        return -1;
    }
    struct rotor_controller_status_t raw = {
        .ctrl_crc = 0,
        .ctrl_counter = counter,
        .ctrl_state = s->state,
        .ctrl_mode = s->mode,
        .frames_received = s->frames_received,
        .frames_sent = s->frames_sent,
        .rejected_dlc = s->rejected_dlc,
        .rejected_id = s->rejected_id,
        .rejected_crc = s->rejected_crc,
        .rejected_counter = s->rejected_counter,
        .rejected_format = s->rejected_format,
        .lost_frames = s->lost_frames,
        .deadline_misses = s->deadline_misses,
        .watchdog_trips = s->watchdog_trips,
        .last_sample_index = s->last_sample_index,
        .saturation_duty1 = (uint16_t)RAW(CONTROLLER_STATUS, SATURATION_DUTY1, s->saturation_duty[0]),
        .saturation_duty2 = (uint16_t)RAW(CONTROLLER_STATUS, SATURATION_DUTY2, s->saturation_duty[1]),
        .frames_ignored = s->frames_ignored,
        .control_samples = s->control_samples,
        .ctrl_session = s->session,
        .ctrl_contract_version = s->contract_version,
    };
    rotor_frame_init(tx, ROTOR_CONTROLLER_STATUS);
    return finish(tx, ROTOR_CONTROLLER_STATUS, rotor_controller_status_pack(tx->data, &raw, tx->length), counter);
}

/* ------------------------------------------------------------------ decoders */

enum rotor_reject rotor_decode_measurement(const uint8_t *data, struct rotor_measurement *m)
{
    struct rotor_plant_measurement_t raw;
    rotor_plant_measurement_unpack(&raw, data, ROTOR_PLANT_MEASUREMENT_LENGTH);
    m->sample_index = raw.sample_index;
    m->u_yf[0] = PHYS(PLANT_MEASUREMENT, UYF_BEARING1, raw.uyf_bearing1);
    m->u_yf[1] = PHYS(PLANT_MEASUREMENT, UYF_BEARING2, raw.uyf_bearing2);
    m->shaft_speed = PHYS(PLANT_MEASUREMENT, SHAFT_SPEED, raw.shaft_speed);
    m->session = raw.meas_session;
    return ROTOR_ACCEPT;
}

enum rotor_reject rotor_decode_command(const uint8_t *data, struct rotor_command *c)
{
    struct rotor_actuator_command_t raw;
    rotor_actuator_command_unpack(&raw, data, ROTOR_ACTUATOR_COMMAND_LENGTH);
    c->sample_index = raw.sample_index_echo;
    c->force[0] = PHYS(ACTUATOR_COMMAND, FORCE_ACTUATOR1, raw.force_actuator1);
    c->force[1] = PHYS(ACTUATOR_COMMAND, FORCE_ACTUATOR2, raw.force_actuator2);
    c->saturated[0] = raw.saturated_actuator1 != 0;
    c->saturated[1] = raw.saturated_actuator2 != 0;
    c->failsafe = raw.failsafe != 0;
    c->session = raw.cmd_session;
    return ROTOR_ACCEPT;
}

enum rotor_reject rotor_decode_plant_status(const uint8_t *data, struct rotor_plant_status *s)
{
    struct rotor_plant_status_t raw;
    rotor_plant_status_unpack(&raw, data, ROTOR_PLANT_STATUS_LENGTH);
    s->state = raw.plant_state;
    s->sample_rate = PHYS(PLANT_STATUS, PLANT_SAMPLE_RATE, raw.plant_sample_rate);
    s->sample_index = raw.plant_sample_index;
    s->session = raw.plant_session;
    s->contract_version = raw.plant_contract_version;
    s->pair_request = raw.pair_request != 0;
    return raw.plant_state > ROTOR_PLANT_STATUS_PLANT_STATE_STOP_CHOICE ? ROTOR_REJECT_FORMAT : ROTOR_ACCEPT;
}

enum rotor_reject rotor_decode_controller_status(const uint8_t *data, struct rotor_controller_status *s)
{
    struct rotor_controller_status_t raw;
    rotor_controller_status_unpack(&raw, data, ROTOR_CONTROLLER_STATUS_LENGTH);
    s->state = raw.ctrl_state;
    s->mode = raw.ctrl_mode;
    s->frames_received = raw.frames_received;
    s->frames_sent = raw.frames_sent;
    s->rejected_dlc = raw.rejected_dlc;
    s->rejected_id = raw.rejected_id;
    s->rejected_crc = raw.rejected_crc;
    s->rejected_counter = raw.rejected_counter;
    s->rejected_format = raw.rejected_format;
    s->lost_frames = raw.lost_frames;
    s->deadline_misses = raw.deadline_misses;
    s->watchdog_trips = raw.watchdog_trips;
    s->last_sample_index = raw.last_sample_index;
    s->saturation_duty[0] = PHYS(CONTROLLER_STATUS, SATURATION_DUTY1, raw.saturation_duty1);
    s->saturation_duty[1] = PHYS(CONTROLLER_STATUS, SATURATION_DUTY2, raw.saturation_duty2);
    s->frames_ignored = raw.frames_ignored;
    s->control_samples = raw.control_samples;
    s->session = raw.ctrl_session;
    s->contract_version = raw.ctrl_contract_version;
    if (raw.ctrl_state > ROTOR_CONTROLLER_STATUS_CTRL_STATE_SHUTDOWN_CHOICE ||
        raw.ctrl_mode > ROTOR_CONTROLLER_STATUS_CTRL_MODE_REALTIME_CHOICE) {
        return ROTOR_REJECT_FORMAT;
    }
    return ROTOR_ACCEPT;
}
