/* The controller: cubic law with saturation and an N-sample delay, watchdog and failsafe, statistics.
 *
 * No I/O and no clock: every call takes `now` (seconds on any monotonic clock) and frames leave through
 * the send callback, so the same core runs on SocketCAN, on an ECU's CAN driver or in a test. Its
 * behaviour is that of the Python reference controller (controller/core.py, controller/process.py),
 * frame for frame: see docs/controller-contract.md.
 */
#ifndef CTRL_CORE_H
#define CTRL_CORE_H

#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>

#include "e2e_p5.h"
#include "rotor_frames.h"

enum ctrl_mode { CTRL_LOCKSTEP = 0, CTRL_REALTIME = 1 };

struct ctrl_config {
    double gamma;          /* N/m^3, <= 0 */
    double force_limit;    /* N, F_max */
    uint32_t delay_samples;
    enum ctrl_mode mode;
    double sample_rate;      /* Hz: real time, the controller's own rate; lock-step, reported only */
    double watchdog_timeout; /* s */
    double status_period;    /* s, 0 = ControllerStatus only at start and exit */
    uint16_t session;        /* 1..65535: bound to this master session; 0: free, pair on request */
    double heartbeat_timeout; /* s: once bound, stop (failure) without PlantStatus of the session */
};

#define CTRL_HEARTBEAT_TIMEOUT 3.0 /* default --heartbeat-timeout [s] */

struct ctrl_law_out {
    double force[2];
    bool saturated[2];
};

struct ctrl_stats {
    uint64_t frames_received, frames_accepted, frames_ignored, frames_foreign, lost_frames;
    uint64_t rejected[ROTOR_REJECT_COUNT];
    uint64_t commands_sent, status_sent, failsafe_commands, control_samples, saturated[2];
    uint64_t deadline_misses, watchdog_trips, watchdog_recoveries;
    uint32_t last_sample_index;
};

enum ctrl_watchdog { CTRL_WD_WAITING, CTRL_WD_OK, CTRL_WD_TRIPPED };

typedef int (*ctrl_send_fn)(void *context, const struct rotor_can_frame *frame);

struct ctrl_core {
    struct ctrl_config config;
    struct ctrl_law_out *line; /* delay line, config.delay_samples entries */
    uint32_t line_pos;
    enum ctrl_watchdog watchdog;
    double last_feed;
    bool has_latest;
    struct rotor_measurement latest;
    struct e2e_p5_monitor monitor[ROTOR_FRAME_COUNT];
    uint8_t tx_counter[ROTOR_FRAME_COUNT];
    struct ctrl_stats stats;
    double next_status;
    bool plant_rate_seen;
    bool stop_requested;
    bool stop_failure; /* the stop is an error (lost master, contract mismatch): exit code 1 */
    const char *stop_reason;
    char stop_text[160];
    /* pairing (docs/bus.md, Sessions) */
    uint16_t session;       /* bound session, 0 while free */
    int32_t bind_to;        /* session to bind to after this frame, -1: none */
    double heartbeat_expires; /* +inf until bound */
    uint8_t foreign_logged[65536 / 8];
    uint8_t length_logged[2][ROTOR_MAX_PAYLOAD + 1]; /* status frames of another length, logged once */
    uint64_t send_failures;
    ctrl_send_fn send;
    void *send_context;
    FILE *log; /* warnings (stderr), may be NULL */
};

/* Checks the configuration (one line into err on failure, -1); allocates the delay line. */
int ctrl_init(struct ctrl_core *core, const struct ctrl_config *config, ctrl_send_fn send, void *context,
              char *err, size_t err_size);
void ctrl_free(struct ctrl_core *core);

/* The undelayed law f = sat(gamma * u^3, +-F_max) for both actuators. */
struct ctrl_law_out ctrl_law(const struct ctrl_config *config, double u1, double u2);

/* Sends the first ControllerStatus; starts the real-time sampler at `now`. */
void ctrl_start(struct ctrl_core *core, double now);
/* One received frame (any frame on the bus): validate, count, act. */
void ctrl_on_frame(struct ctrl_core *core, const struct rotor_can_frame *frame, double now);
/* Between frames (both modes): heartbeat, watchdog check (failsafe command on a trip), periodic status. */
void ctrl_housekeeping(struct ctrl_core *core, double now);
/* When housekeeping is next due (may be +inf). */
double ctrl_next_deadline(const struct ctrl_core *core);
/* Real time: count a deadline miss when a measurement read at read_at was answered after one period. */
void ctrl_answered(struct ctrl_core *core, double read_at, double sent_at);
/* The periodic status if due. */
void ctrl_status_if_due(struct ctrl_core *core, double now);
/* Final ControllerStatus with state SHUTDOWN. */
void ctrl_finish(struct ctrl_core *core, double now);
/* Request a clean stop (signal handler context: only sets fields). */
void ctrl_request_stop(struct ctrl_core *core, const char *reason);
/* Heartbeat check: a bound controller stops (failure) after heartbeat_timeout s without PlantStatus. */
void ctrl_check_heartbeat(struct ctrl_core *core, double now);

/* The statistics as one JSON object (keys sorted, those of the Python controller). */
void ctrl_write_stats_json(const struct ctrl_core *core, FILE *out);

#endif
