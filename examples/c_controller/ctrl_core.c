/* The controller core: see ctrl_core.h. */
#include "ctrl_core.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define GAMMA_MIN (-1e16)
#define FORCE_LIMIT_MAX (134.217727) /* the ActuatorCommand force range */
#define DELAY_MAX (1000u) /* controller.law.DELAY_MAX */
#define SAMPLE_RATE_MIN (10.0) /* controller.law */
#define SAMPLE_RATE_MAX (20000.0)
#define TIMEOUT_MAX (3600.0)

int ctrl_init(struct ctrl_core *core, const struct ctrl_config *config, ctrl_send_fn send, void *context,
              char *err, size_t err_size)
{
    memset(core, 0, sizeof *core);
    const struct ctrl_config *c = config;
    const char *bad = NULL;
    if (!(isfinite(c->gamma) && c->gamma >= GAMMA_MIN && c->gamma <= 0.0)) {
        bad = "gamma must be in [-1e16, 0] N/m^3";
    } else if (!(c->force_limit > 0.0 && c->force_limit <= FORCE_LIMIT_MAX)) {
        bad = "force limit must be in (0, 134.217727] N";
    } else if (c->delay_samples > DELAY_MAX) {
        bad = "delay must be in [0, 1000] samples";
    } else if (!(c->sample_rate >= SAMPLE_RATE_MIN && c->sample_rate <= SAMPLE_RATE_MAX)) {
        bad = "sample rate must be in [10, 20000] Hz";
    } else if (!(c->watchdog_timeout > 0.0 && c->watchdog_timeout <= TIMEOUT_MAX)) {
        bad = "watchdog timeout must be in (0, 3600] s";
    } else if (!(c->status_period >= 0.0 && c->status_period <= TIMEOUT_MAX)) {
        bad = "status period must be in [0, 3600] s";
    } else if (!(c->heartbeat_timeout > 0.0 && c->heartbeat_timeout <= TIMEOUT_MAX)) {
        bad = "heartbeat timeout must be in (0, 3600] s";
    }
    if (bad != NULL) {
        snprintf(err, err_size, "%s", bad);
        return -1;
    }
    core->config = *c;
    if (c->delay_samples > 0) {
        core->line = calloc(c->delay_samples, sizeof *core->line); /* zero force, not saturated */
        if (core->line == NULL) {
            snprintf(err, err_size, "cannot allocate a delay line of %u samples", (unsigned)c->delay_samples);
            return -1;
        }
    }
    core->watchdog = CTRL_WD_WAITING;
    core->last_feed = -INFINITY;
    core->next_status = INFINITY;
    core->session = c->session;
    core->bind_to = -1;
    core->heartbeat_expires = INFINITY;
    core->send = send;
    core->send_context = context;
    core->log = stderr;
    return 0;
}

void ctrl_free(struct ctrl_core *core)
{
    free(core->line);
    core->line = NULL;
}

void ctrl_request_stop(struct ctrl_core *core, const char *reason)
{
    if (!core->stop_requested) {
        core->stop_requested = true;
        core->stop_reason = reason;
    }
}

static void stop_failure(struct ctrl_core *core, const char *text)
{
    if (!core->stop_requested) {
        snprintf(core->stop_text, sizeof core->stop_text, "%s", text);
        core->stop_requested = true;
        core->stop_failure = true;
        core->stop_reason = core->stop_text;
    }
}

static void contract_mismatch(struct ctrl_core *core, uint8_t theirs)
{
    char text[160];
    if (theirs == 0) {
        snprintf(text, sizeof text, "the master speaks bus contract version 1 (unversioned), this controller "
                 "version %d", ROTOR_DBC_BUS_CONTRACT_VERSION);
    } else {
        snprintf(text, sizeof text, "the master speaks bus contract version %u, this controller version %d",
                 (unsigned)theirs, ROTOR_DBC_BUS_CONTRACT_VERSION);
    }
    stop_failure(core, text);
}

void ctrl_check_heartbeat(struct ctrl_core *core, double now)
{
    if (now > core->heartbeat_expires && !core->stop_requested) {
        char text[160];
        snprintf(text, sizeof text, "master heartbeat lost: no PlantStatus of session 0x%04X for %g s",
                 (unsigned)core->session, core->config.heartbeat_timeout);
        stop_failure(core, text);
    }
}

/* ------------------------------------------------------------------ law */

static double saturate(double f, double fmax, bool *saturated)
{
    *saturated = false;
    if (f > fmax) {
        *saturated = true;
        return fmax;
    }
    if (f < -fmax) {
        *saturated = true;
        return -fmax;
    }
    return f;
}

struct ctrl_law_out ctrl_law(const struct ctrl_config *config, double u1, double u2)
{
    struct ctrl_law_out out;
    double g = config->gamma;
    /* left to right, as the reference: ((g * u) * u) * u; build with -ffp-contract=off (no FMA) */
    out.force[0] = saturate(g * u1 * u1 * u1, config->force_limit, &out.saturated[0]);
    out.force[1] = saturate(g * u2 * u2 * u2, config->force_limit, &out.saturated[1]);
    return out;
}

static struct ctrl_law_out law_step(struct ctrl_core *core, double u1, double u2)
{
    struct ctrl_law_out out = ctrl_law(&core->config, u1, u2);
    uint32_t n = core->config.delay_samples;
    if (n == 0) {
        return out;
    }
    struct ctrl_law_out delayed = core->line[core->line_pos];
    core->line[core->line_pos] = out;
    core->line_pos = (core->line_pos + 1) % n;
    return delayed;
}

static void law_reset(struct ctrl_core *core)
{
    if (core->line != NULL) {
        memset(core->line, 0, core->config.delay_samples * sizeof *core->line);
    }
    core->line_pos = 0;
}

/* ------------------------------------------------------------------ frames out */

static void transmit(struct ctrl_core *core, const struct rotor_can_frame *frame)
{
    if (core->send(core->send_context, frame) != 0) {
        core->send_failures++;
    }
}

static void send_command(struct ctrl_core *core, const struct rotor_command *cmd)
{
    struct ctrl_stats *s = &core->stats;
    s->commands_sent++;
    s->saturated[0] += cmd->saturated[0];
    s->saturated[1] += cmd->saturated[1];
    s->failsafe_commands += cmd->failsafe;
    struct rotor_can_frame frame;
    if (rotor_encode_command(cmd, core->tx_counter[ROTOR_COMMAND]++, &frame) == 0) {
        transmit(core, &frame);
    }
}

static void law_command(struct ctrl_core *core, const struct rotor_measurement *m)
{
    struct ctrl_law_out out = law_step(core, m->u_yf[0], m->u_yf[1]);
    core->stats.control_samples++;
    struct rotor_command cmd = {m->sample_index, {out.force[0], out.force[1]},
                                {out.saturated[0], out.saturated[1]}, false, core->session};
    send_command(core, &cmd);
}

static void failsafe_command(struct ctrl_core *core)
{
    struct rotor_command cmd = {core->has_latest ? core->latest.sample_index : 0u, {0.0, 0.0}, {false, false},
                                true, core->session};
    send_command(core, &cmd);
}

static uint8_t ctrl_state(const struct ctrl_core *core)
{
    if (core->watchdog == CTRL_WD_OK) {
        return ROTOR_CONTROLLER_STATUS_CTRL_STATE_RUNNING_CHOICE;
    }
    return core->has_latest ? ROTOR_CONTROLLER_STATUS_CTRL_STATE_FAILSAFE_CHOICE
                            : ROTOR_CONTROLLER_STATUS_CTRL_STATE_INIT_CHOICE;
}

static double duty(uint64_t saturated, uint64_t commands)
{
    if (commands == 0) {
        return 0.0;
    }
    double d = (double)saturated / (double)commands;
    return d > 1.0 ? 1.0 : d;
}

static void send_status(struct ctrl_core *core, double now, uint8_t state)
{
    struct ctrl_stats *s = &core->stats;
    s->status_sent++; /* counted first: the frame includes itself */
    struct rotor_controller_status st = {
        .state = state,
        .mode = core->config.mode == CTRL_LOCKSTEP ? ROTOR_CONTROLLER_STATUS_CTRL_MODE_LOCKSTEP_CHOICE
                                                   : ROTOR_CONTROLLER_STATUS_CTRL_MODE_REALTIME_CHOICE,
        .frames_received = (uint32_t)s->frames_received,
        .frames_sent = (uint32_t)(s->commands_sent + s->status_sent),
        .rejected_dlc = (uint32_t)s->rejected[ROTOR_REJECT_DLC],
        .rejected_id = (uint32_t)s->rejected[ROTOR_REJECT_UNKNOWN_ID],
        .rejected_crc = (uint32_t)s->rejected[ROTOR_REJECT_CRC],
        .rejected_counter = (uint32_t)s->rejected[ROTOR_REJECT_COUNTER],
        .rejected_format = (uint32_t)s->rejected[ROTOR_REJECT_FORMAT],
        .lost_frames = (uint32_t)s->lost_frames,
        .deadline_misses = (uint32_t)s->deadline_misses,
        .watchdog_trips = (uint32_t)s->watchdog_trips,
        .last_sample_index = s->last_sample_index,
        .frames_ignored = (uint32_t)(s->frames_ignored + s->frames_foreign),
        .control_samples = (uint32_t)s->control_samples,
        .saturation_duty = {duty(s->saturated[0], s->commands_sent), duty(s->saturated[1], s->commands_sent)},
        .session = core->session,
        .contract_version = ROTOR_DBC_BUS_CONTRACT_VERSION,
    };
    struct rotor_can_frame frame;
    if (rotor_encode_controller_status(&st, core->tx_counter[ROTOR_CONTROLLER_STATUS]++, &frame) == 0) {
        transmit(core, &frame);
    }
    double period = core->config.status_period;
    core->next_status = period > 0.0 ? now + period : INFINITY;
}

/* ------------------------------------------------------------------ watchdog */

static void watchdog_feed(struct ctrl_core *core, double now)
{
    core->last_feed = now;
    if (core->watchdog == CTRL_WD_TRIPPED) {
        core->stats.watchdog_recoveries++;
    }
    core->watchdog = CTRL_WD_OK;
}

/* True exactly when the watchdog trips at this check. */
static bool watchdog_poll(struct ctrl_core *core, double now)
{
    if (core->watchdog == CTRL_WD_OK && now - core->last_feed > core->config.watchdog_timeout) {
        core->watchdog = CTRL_WD_TRIPPED;
        core->stats.watchdog_trips++;
        if (core->config.mode == CTRL_REALTIME) {
            law_reset(core); /* stale forces never return */
        } /* lock-step keeps the delay line: answers stay reproducible */
        failsafe_command(core);
        return true;
    }
    return false;
}

/* ------------------------------------------------------------------ frames in */

static void on_measurement(struct ctrl_core *core, const struct rotor_measurement *m, double now)
{
    watchdog_feed(core, now);
    core->latest = *m;
    core->has_latest = true;
    core->stats.last_sample_index = m->sample_index;
    law_command(core, m); /* both modes answer every measurement at once; the master applies it (at k + L) */
}

static void on_plant_status(struct ctrl_core *core, const struct rotor_plant_status *s, double now)
{
    core->heartbeat_expires = now + core->config.heartbeat_timeout;
    if (s->contract_version != ROTOR_DBC_BUS_CONTRACT_VERSION) {
        contract_mismatch(core, s->contract_version);
        return;
    }
    double rate = core->config.sample_rate;
    if (!core->plant_rate_seen && s->sample_rate > 0.0 && fabs(s->sample_rate - rate) > 1e-6 * rate &&
        core->log != NULL) {
        fprintf(core->log,
                "controller: warning: the master reports %g Hz, --sample-rate is %g Hz (the delay counts "
                "samples)\n",
                s->sample_rate, rate);
    }
    core->plant_rate_seen = true;
    if (s->state == ROTOR_PLANT_STATUS_PLANT_STATE_STOP_CHOICE) {
        ctrl_request_stop(core, "PlantStatus STOP");
    }
}

/* A valid frame of another session: pair with it if it asks for a free controller, else log it once. */
static void on_foreign(struct ctrl_core *core, int frame, uint16_t session, const struct rotor_plant_status *ps)
{
    if (frame == ROTOR_PLANT_STATUS && core->session == 0 && ps->pair_request &&
        ps->state == ROTOR_PLANT_STATUS_PLANT_STATE_INIT_CHOICE && core->bind_to < 0) {
        core->bind_to = session;
        if (ps->contract_version != ROTOR_DBC_BUS_CONTRACT_VERSION) {
            contract_mismatch(core, ps->contract_version);
        }
        return;
    }
    uint8_t bit = (uint8_t)(1u << (session & 7u));
    if (session != 0 && !(core->foreign_logged[session >> 3] & bit)) {
        core->foreign_logged[session >> 3] |= bit;
        if (core->log != NULL) {
            if (core->session != 0) {
                fprintf(core->log, "controller: ignoring frames of session 0x%04X (another master-controller pair "
                        "on this bus); this controller: session 0x%04X\n", (unsigned)session,
                        (unsigned)core->session);
            } else {
                fprintf(core->log, "controller: ignoring frames of session 0x%04X (another master-controller pair "
                        "on this bus); this controller: unbound\n", (unsigned)session);
            }
        }
    }
}


static void bind_pending(struct ctrl_core *core, double now)
{
    int32_t session = core->bind_to;
    core->bind_to = -1;
    if (core->stop_requested || session < 0) {
        return;
    }
    core->session = (uint16_t)session;
    for (int i = 0; i < ROTOR_FRAME_COUNT; i++) { /* counters start afresh */
        e2e_p5_monitor_reset(&core->monitor[i]);
    }
    core->heartbeat_expires = now + core->config.heartbeat_timeout;
    if (core->log != NULL) {
        fprintf(core->log, "controller: paired with master session 0x%04X\n", (unsigned)core->session);
    }
    send_status(core, now, ctrl_state(core)); /* the answer the master waits for */
}

/* A status frame with a valid CRC but another length comes from a node of another contract version. */
static void other_contract_length(struct ctrl_core *core, const struct rotor_can_frame *rx, int frame)
{
    if (frame != ROTOR_PLANT_STATUS && frame != ROTOR_CONTROLLER_STATUS) {
        return;
    }
    const struct rotor_frame_info *info = &rotor_frame_table[frame];
    int which = frame == ROTOR_PLANT_STATUS ? 0 : 1;
    if (rx->length < 4 || rx->length > ROTOR_MAX_PAYLOAD || core->length_logged[which][rx->length] ||
        !e2e_p5_check(rx->data, rx->length, info->data_id)) {
        return;
    }
    core->length_logged[which][rx->length] = 1;
    if (core->log != NULL) {
        fprintf(core->log, "controller: ignoring a master of another contract version: %s frame of %u bytes: the "
                "sender speaks another bus contract version (this side: version %d, %u bytes)\n", info->name,
                (unsigned)rx->length, ROTOR_DBC_BUS_CONTRACT_VERSION, (unsigned)info->length);
    }
}

/* Validation, decoding, session, own kind, counter: the order of buscontract.endpoint.Endpoint.accept. */
static void accept_frame(struct ctrl_core *core, const struct rotor_can_frame *rx, double now)
{
    struct ctrl_stats *s = &core->stats;
    s->frames_received++;
    int frame;
    enum rotor_reject reason = rotor_validate(rx, &frame);
    if (reason != ROTOR_ACCEPT) {
        s->rejected[reason]++;
        if (reason == ROTOR_REJECT_DLC) {
            other_contract_length(core, rx, frame);
        }
        return;
    }
    struct rotor_measurement m;
    struct rotor_plant_status ps;
    struct rotor_command cmd;
    struct rotor_controller_status cs;
    uint16_t session;
    enum rotor_reject decoded = ROTOR_ACCEPT;
    switch (frame) {
    case ROTOR_MEASUREMENT:
        decoded = rotor_decode_measurement(rx->data, &m);
        session = m.session;
        break;
    case ROTOR_PLANT_STATUS:
        decoded = rotor_decode_plant_status(rx->data, &ps);
        session = ps.session;
        break;
    case ROTOR_COMMAND:
        decoded = rotor_decode_command(rx->data, &cmd);
        session = cmd.session;
        break;
    default:
        decoded = rotor_decode_controller_status(rx->data, &cs);
        session = cs.session;
        break;
    }
    if (decoded != ROTOR_ACCEPT) {
        s->rejected[ROTOR_REJECT_FORMAT]++;
        return;
    }
    if (session != core->session) {
        s->frames_foreign++;
        on_foreign(core, frame, session, &ps);
        return;
    }
    if (rotor_frame_table[frame].sender == ROTOR_NODE_CTRL) { /* its echo or a second controller */
        s->frames_ignored++;
        return;
    }
    int lost = e2e_p5_monitor_check(&core->monitor[frame], rx->data[2]);
    if (lost < 0) {
        s->rejected[ROTOR_REJECT_COUNTER]++;
        return;
    }
    s->lost_frames += (uint64_t)lost;
    s->frames_accepted++;
    if (frame == ROTOR_MEASUREMENT) {
        on_measurement(core, &m, now);
    } else {
        on_plant_status(core, &ps, now);
    }
}

void ctrl_on_frame(struct ctrl_core *core, const struct rotor_can_frame *rx, double now)
{
    accept_frame(core, rx, now);
    if (core->bind_to >= 0) {
        bind_pending(core, now);
    }
}

/* ------------------------------------------------------------------ scheduling */

void ctrl_start(struct ctrl_core *core, double now)
{
    if (core->session != 0) {
        core->heartbeat_expires = now + core->config.heartbeat_timeout;
    }
    send_status(core, now, ctrl_state(core));
}

void ctrl_status_if_due(struct ctrl_core *core, double now)
{
    if (now >= core->next_status) {
        send_status(core, now, ctrl_state(core));
    }
}

void ctrl_housekeeping(struct ctrl_core *core, double now)
{
    ctrl_check_heartbeat(core, now);
    watchdog_poll(core, now);
    ctrl_status_if_due(core, now);
}

double ctrl_next_deadline(const struct ctrl_core *core)
{
    double expires = core->watchdog == CTRL_WD_OK ? core->last_feed + core->config.watchdog_timeout : INFINITY;
    if (core->heartbeat_expires < expires) {
        expires = core->heartbeat_expires;
    }
    return expires < core->next_status ? expires : core->next_status;
}

void ctrl_answered(struct ctrl_core *core, double read_at, double sent_at)
{
    if (core->config.mode == CTRL_REALTIME && sent_at - read_at > 1.0 / core->config.sample_rate) {
        core->stats.deadline_misses++; /* its own share of the master's latency budget overran */
    }
}

void ctrl_finish(struct ctrl_core *core, double now)
{
    send_status(core, now, ROTOR_CONTROLLER_STATUS_CTRL_STATE_SHUTDOWN_CHOICE);
}

/* ------------------------------------------------------------------ statistics */

void ctrl_write_stats_json(const struct ctrl_core *core, FILE *out)
{
    const struct ctrl_stats *s = &core->stats;
    uint64_t rejected_total = 0;
    for (int r = 1; r < ROTOR_REJECT_COUNT; r++) {
        rejected_total += s->rejected[r];
    }
    double d1 = s->commands_sent ? (double)s->saturated[0] / (double)s->commands_sent : 0.0;
    double d2 = s->commands_sent ? (double)s->saturated[1] / (double)s->commands_sent : 0.0;
    char session[16] = "unbound";
    if (core->session != 0) {
        snprintf(session, sizeof session, "0x%04X", (unsigned)core->session);
    }
    fprintf(out,
            "{\"commands_sent\": %llu, \"control_samples\": %llu, \"deadline_misses\": %llu, "
            "\"failsafe_commands\": %llu, \"frames_accepted\": %llu, \"frames_foreign\": %llu, "
            "\"frames_ignored\": %llu, \"frames_received\": %llu, \"frames_sent\": %llu, \"last_sample_index\": %lu, "
            "\"lost_frames\": %llu, \"rejected\": {\"counter\": %llu, \"crc\": %llu, \"dlc\": %llu, "
            "\"format\": %llu, \"unknown_id\": %llu}, \"rejected_total\": %llu, "
            "\"saturated_commands\": [%llu, %llu], \"saturation_duty\": [%.17g, %.17g], \"session\": \"%s\", "
            "\"status_sent\": %llu, \"stop_reason\": \"%s\", \"watchdog_recoveries\": %llu, \"watchdog_trips\": %llu}\n",
            (unsigned long long)s->commands_sent, (unsigned long long)s->control_samples,
            (unsigned long long)s->deadline_misses, (unsigned long long)s->failsafe_commands,
            (unsigned long long)s->frames_accepted, (unsigned long long)s->frames_foreign,
            (unsigned long long)s->frames_ignored,
            (unsigned long long)s->frames_received, (unsigned long long)(s->commands_sent + s->status_sent),
            (unsigned long)s->last_sample_index, (unsigned long long)s->lost_frames,
            (unsigned long long)s->rejected[ROTOR_REJECT_COUNTER], (unsigned long long)s->rejected[ROTOR_REJECT_CRC],
            (unsigned long long)s->rejected[ROTOR_REJECT_DLC], (unsigned long long)s->rejected[ROTOR_REJECT_FORMAT],
            (unsigned long long)s->rejected[ROTOR_REJECT_UNKNOWN_ID], (unsigned long long)rejected_total,
            (unsigned long long)s->saturated[0], (unsigned long long)s->saturated[1], d1, d2, session,
            (unsigned long long)s->status_sent, core->stop_reason ? core->stop_reason : "bus failure",
            (unsigned long long)s->watchdog_recoveries, (unsigned long long)s->watchdog_trips);
}
