/* The bus contract's frames in physical units, over the codec generated from rotor.dbc.
 *
 * Everything a node needs to speak the contract is here: the frame table (id, length, E2E data id,
 * sender), receive-side validation in the order the Python codec applies it, and typed encode/decode
 * with the DBC's scaling. Encoding rounds (value - offset) / scale to the nearest integer with ties to
 * even (rint in the default rounding mode), as Python's round() does, so the bytes equal those of
 * buscontract.codec.Codec; decoding computes raw * scale + offset in double. Plain C99, no I/O.
 */
#ifndef ROTOR_FRAMES_H
#define ROTOR_FRAMES_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "rotor_contract.h"
#include "rotor_dbc.h"

#ifdef __cplusplus
extern "C" {
#endif

#define ROTOR_MAX_PAYLOAD 64u

enum rotor_frame {
    ROTOR_MEASUREMENT = 0,
    ROTOR_PLANT_STATUS = 1,
    ROTOR_COMMAND = 2,
    ROTOR_CONTROLLER_STATUS = 3,
    ROTOR_FRAME_COUNT = 4
};

enum rotor_node { ROTOR_NODE_PLANT = 0, ROTOR_NODE_CTRL = 1 };

struct rotor_frame_info {
    const char *name;
    uint32_t id;       /* 11-bit standard id */
    uint8_t length;    /* payload bytes (CAN FD) */
    uint16_t data_id;  /* E2E profile 5 data id */
    enum rotor_node sender;
    uint32_t cycle_time_ms; /* DBC GenMsgCycleTime, 0 = event-driven */
};

extern const struct rotor_frame_info rotor_frame_table[ROTOR_FRAME_COUNT];

/* Why a received frame is dropped; the names are those of the controller statistics. */
enum rotor_reject {
    ROTOR_ACCEPT = 0,
    ROTOR_REJECT_DLC,
    ROTOR_REJECT_UNKNOWN_ID,
    ROTOR_REJECT_CRC,
    ROTOR_REJECT_COUNTER,
    ROTOR_REJECT_FORMAT,
    ROTOR_REJECT_COUNT
};

extern const char *const rotor_reject_name[ROTOR_REJECT_COUNT];

/* A CAN (FD) frame, independent of the driver (SocketCAN, an ECU's CAN controller, a pipe). */
struct rotor_can_frame {
    uint32_t id;
    bool extended, remote, error, fd, brs;
    uint8_t length;
    uint8_t data[ROTOR_MAX_PAYLOAD];
};

struct rotor_measurement {
    uint32_t sample_index;
    double u_yf[2];     /* m */
    double shaft_speed; /* rad/s */
    uint16_t session;   /* MeasSession */
};

struct rotor_command {
    uint32_t sample_index;
    double force[2];    /* N */
    bool saturated[2];
    bool failsafe;
    uint16_t session;   /* CmdSession */
};

struct rotor_plant_status {
    uint8_t state;      /* ROTOR_PLANT_STATUS_PLANT_STATE_*_CHOICE */
    double sample_rate; /* Hz */
    uint32_t sample_index;
    uint16_t session;         /* PlantSession */
    uint8_t contract_version; /* PlantContractVersion */
    bool pair_request;        /* PairRequest */
};

struct rotor_controller_status {
    uint8_t state, mode; /* ROTOR_CONTROLLER_STATUS_CTRL_STATE_* / _CTRL_MODE_*_CHOICE */
    uint32_t frames_received, frames_sent, rejected_dlc, rejected_id, rejected_crc, rejected_counter,
        rejected_format, lost_frames, deadline_misses, watchdog_trips, last_sample_index, frames_ignored,
        control_samples;
    double saturation_duty[2]; /* 0 .. 1 */
    uint16_t session;          /* CtrlSession, 0 while free */
    uint8_t contract_version;  /* CtrlContractVersion */
};

/* Index in rotor_frame_table of a standard id, or -1. */
int rotor_frame_of_id(uint32_t id);

/* Format, id, length and CRC of a received frame (counter and enum values are checked later);
 * *frame is set to its table index when the id is known. */
enum rotor_reject rotor_validate(const struct rotor_can_frame *rx, int *frame);

/* A frame of the contract with the table's id, flags and length, payload zeroed. */
void rotor_frame_init(struct rotor_can_frame *tx, enum rotor_frame frame);

/* Encoders: -1 when a value lies outside its DBC range or is not finite (nothing is written),
 * else 0; the payload gets the E2E counter and CRC. */
int rotor_encode_measurement(const struct rotor_measurement *m, uint8_t counter, struct rotor_can_frame *tx);
int rotor_encode_command(const struct rotor_command *c, uint8_t counter, struct rotor_can_frame *tx);
int rotor_encode_plant_status(const struct rotor_plant_status *s, uint8_t counter, struct rotor_can_frame *tx);
int rotor_encode_controller_status(const struct rotor_controller_status *s, uint8_t counter,
                                   struct rotor_can_frame *tx);

/* Decoders of validated payloads: ROTOR_REJECT_FORMAT for an undefined enum value, else ROTOR_ACCEPT. */
enum rotor_reject rotor_decode_measurement(const uint8_t *data, struct rotor_measurement *m);
enum rotor_reject rotor_decode_command(const uint8_t *data, struct rotor_command *c);
enum rotor_reject rotor_decode_plant_status(const uint8_t *data, struct rotor_plant_status *s);
enum rotor_reject rotor_decode_controller_status(const uint8_t *data, struct rotor_controller_status *s);

#ifdef __cplusplus
}
#endif

#endif
