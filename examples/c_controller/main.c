/* rotor_ctrl: the example foundation-actuator controller in C (see README.md).
 *
 *   rotor_ctrl --gamma G --force-limit F --sample-rate HZ [--delay-samples N] [--mode lockstep|realtime]
 *              [--watchdog-timeout S] [--status-period S] [--bus socketcan:IFNAME | --stdio]
 *              [--session ID] [--heartbeat-timeout S] [--stats-json PATH]
 *
 * Exit codes: 0 clean shutdown (SIGINT, SIGTERM or PlantStatus STOP), 1 bus failure, master heartbeat lost
 * or master on another bus contract version, 2 bad command line.
 * The statistics are printed as one JSON line on stdout (on stderr with --stdio, where stdout carries
 * the frames).
 */
#define _POSIX_C_SOURCE 200809L
#include <errno.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "can_io.h"
#include "ctrl_core.h"

#define PROG "rotor_ctrl"
#define MAX_WAIT_S 0.05 /* longest blocking wait: bounds the reaction to signals */

static volatile sig_atomic_t stop_signal = 0;

static void on_signal(int signum)
{
    stop_signal = signum;
}

static double monotonic_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

static int usage_error(const char *fmt, const char *a, const char *b)
{
    fprintf(stderr, "%s: error: ", PROG);
    fprintf(stderr, fmt, a, b);
    fputc('\n', stderr);
    return 2;
}

/* A number in [lo, hi] ((lo, hi] with lo_open); on failure prints the allowed range and returns -1. */
static int parse_number(const char *option, const char *text, double lo, double hi, int lo_open, int integer,
                        const char *unit, double *out)
{
    char *end = NULL;
    errno = 0;
    double v = strtod(text, &end);
    int ok = end != text && *end == '\0' && errno == 0 && isfinite(v) && (lo_open ? v > lo : v >= lo) &&
             v <= hi && (!integer || v == floor(v));
    if (!ok) {
        fprintf(stderr, "%s: error: argument %s: must be %s in %c%.10g, %.10g]%s%s, got '%s'\n", PROG, option,
                integer ? "an integer" : "a number", lo_open ? '(' : '[', lo, hi, *unit ? " " : "", unit, text);
        return -1;
    }
    *out = v;
    return 0;
}

struct options {
    struct ctrl_config config;
    int have_gamma, have_force, have_rate, have_timeout, use_stdio;
    const char *ifname;
    const char *stats_json;
};

static int parse_args(int argc, char **argv, struct options *o)
{
    memset(o, 0, sizeof *o);
    o->config.mode = CTRL_LOCKSTEP;
    o->config.status_period = 0.1;
    o->config.heartbeat_timeout = CTRL_HEARTBEAT_TIMEOUT;
    o->ifname = "vcan0";
    for (int i = 1; i < argc; i++) {
        const char *opt = argv[i];
        if (strcmp(opt, "--stdio") == 0) {
            o->use_stdio = 1;
            continue;
        }
        if (strcmp(opt, "--help") == 0 || strcmp(opt, "-h") == 0) {
            printf("usage: %s --gamma G --force-limit F --sample-rate HZ [--delay-samples N] "
                   "[--mode lockstep|realtime] [--watchdog-timeout S] [--status-period S] "
                   "[--bus socketcan:IFNAME | --stdio] [--session ID] [--heartbeat-timeout S] "
                   "[--stats-json PATH]\n", PROG);
            exit(0);
        }
        if (i + 1 >= argc) {
            return usage_error("argument %s: expected a value%s", opt, "");
        }
        const char *val = argv[++i];
        double v;
        int rc = 0;
        if (strcmp(opt, "--gamma") == 0) {
            rc = parse_number(opt, val, -1e16, 0.0, 0, 0, "N/m^3", &o->config.gamma);
            o->have_gamma = 1;
        } else if (strcmp(opt, "--force-limit") == 0) {
            rc = parse_number(opt, val, 0.0, 134.217727, 1, 0, "N", &o->config.force_limit);
            o->have_force = 1;
        } else if (strcmp(opt, "--sample-rate") == 0) {
            rc = parse_number(opt, val, 10.0, 20000.0, 0, 0, "Hz", &o->config.sample_rate); /* controller.law */
            o->have_rate = 1;
        } else if (strcmp(opt, "--delay-samples") == 0) {
            rc = parse_number(opt, val, 0.0, 1000.0, 0, 1, "", &v); /* controller.law.DELAY_MAX */
            o->config.delay_samples = (uint32_t)v;
        } else if (strcmp(opt, "--watchdog-timeout") == 0) {
            rc = parse_number(opt, val, 0.0, 3600.0, 1, 0, "s", &o->config.watchdog_timeout);
            o->have_timeout = 1;
        } else if (strcmp(opt, "--session") == 0) {
            rc = parse_number(opt, val, 1.0, 65535.0, 0, 1, "", &v);
            o->config.session = (uint16_t)v;
        } else if (strcmp(opt, "--heartbeat-timeout") == 0) {
            rc = parse_number(opt, val, 0.0, 3600.0, 1, 0, "s", &o->config.heartbeat_timeout);
        } else if (strcmp(opt, "--status-period") == 0) {
            rc = parse_number(opt, val, 0.0, 3600.0, 0, 0, "s", &o->config.status_period);
        } else if (strcmp(opt, "--mode") == 0) {
            if (strcmp(val, "lockstep") == 0) {
                o->config.mode = CTRL_LOCKSTEP;
            } else if (strcmp(val, "realtime") == 0) {
                o->config.mode = CTRL_REALTIME;
            } else {
                return usage_error("argument --mode: must be lockstep or realtime, got '%s'%s", val, "");
            }
        } else if (strcmp(opt, "--bus") == 0) {
            if (strncmp(val, "socketcan:", 10) != 0 || val[10] == '\0') {
                return usage_error("argument --bus: must be socketcan:IFNAME, got '%s'%s", val, "");
            }
            o->ifname = val + 10;
        } else if (strcmp(opt, "--stats-json") == 0) {
            o->stats_json = val;
        } else {
            return usage_error("unknown argument %s%s", opt, "");
        }
        if (rc != 0) {
            return 2;
        }
    }
    if (!o->have_gamma || !o->have_force || !o->have_rate) {
        return usage_error("the arguments --gamma, --force-limit and --sample-rate are required%s%s", "", "");
    }
    if (!o->have_timeout) { /* 1 s in lock-step (the master may pause); 20 samples, >= 50 ms, in real time */
        double twenty = 20.0 / o->config.sample_rate;
        o->config.watchdog_timeout = o->config.mode == CTRL_LOCKSTEP ? 1.0 : (twenty > 0.05 ? twenty : 0.05);
    }
    return 0;
}

static int send_frame(void *context, const struct rotor_can_frame *frame)
{
    return can_io_write((struct can_io *)context, frame);
}

/* Both modes: answer each measurement as it arrives; between frames, heartbeat, watchdog and status. */
static int serve(struct can_io *io, struct ctrl_core *core)
{
    while (!core->stop_requested && !stop_signal) {
        double now = monotonic_s();
        double wake = ctrl_next_deadline(core);
        if (wake > now + MAX_WAIT_S) {
            wake = now + MAX_WAIT_S;
        }
        int ready = can_io_wait(io, wake - now);
        if (ready < 0) {
            return -1;
        }
        if (ready > 0) {
            struct rotor_can_frame rx;
            int rc;
            while ((rc = can_io_read(io, &rx)) == 1) { /* drain: the heartbeat is judged after the frames */
                double read_at = monotonic_s();
                ctrl_on_frame(core, &rx, read_at);
                ctrl_answered(core, read_at, monotonic_s());
            }
            if (rc < 0) {
                return -1;
            }
        }
        ctrl_housekeeping(core, monotonic_s());
    }
    return 0;
}

int main(int argc, char **argv)
{
    struct options o;
    int rc = parse_args(argc, argv, &o);
    if (rc != 0) {
        return rc;
    }
    FILE *probe = NULL;
    if (o.stats_json != NULL && (probe = fopen(o.stats_json, "a")) == NULL) {
        fprintf(stderr, "%s: error: argument --stats-json: cannot write %s: %s\n", PROG, o.stats_json,
                strerror(errno));
        return 2;
    }
    if (probe != NULL) {
        fclose(probe);
    }
    struct can_io io;
    char err[256];
    if (o.use_stdio ? can_io_open_stdio(&io) : can_io_open_socketcan(&io, o.ifname, err, sizeof err)) {
        fprintf(stderr, "%s: %s\n", PROG, o.use_stdio ? "cannot use stdin/stdout" : err);
        return 1;
    }
    struct ctrl_core core;
    if (ctrl_init(&core, &o.config, send_frame, &io, err, sizeof err) != 0) {
        fprintf(stderr, "%s: error: %s\n", PROG, err);
        return 2;
    }
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal; /* no SA_RESTART: a signal ends the wait */
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);
    char pairing[40] = "unbound (pairs on request)";
    if (o.config.session != 0) {
        snprintf(pairing, sizeof pairing, "session 0x%04X", (unsigned)o.config.session);
    }
    fprintf(stderr, "%s: %s on %s, gamma=%g N/m^3, F_max=%g N, N=%u, %g Hz, watchdog %g s, %s, contract '%s'\n",
            PROG, o.config.mode == CTRL_LOCKSTEP ? "lockstep" : "realtime", io.description, o.config.gamma,
            o.config.force_limit, (unsigned)o.config.delay_samples, o.config.sample_rate, o.config.watchdog_timeout,
            pairing, ROTOR_CONTRACT_VERSION);
    ctrl_start(&core, monotonic_s());
    int failed = serve(&io, &core) != 0;
    if (stop_signal) {
        ctrl_request_stop(&core, stop_signal == SIGINT ? "SIGINT" : "SIGTERM");
    }
    if (!failed) {
        ctrl_finish(&core, monotonic_s());
        if (core.stop_failure) {
            fprintf(stderr, "%s: %s\n", PROG, core.stop_reason);
            failed = 1;
        }
    } else {
        fprintf(stderr, "%s: bus failure: %s\n", PROG, o.use_stdio ? "stdin closed" : strerror(errno));
    }
    FILE *out = o.use_stdio ? stderr : stdout;
    ctrl_write_stats_json(&core, out);
    fflush(out);
    if (o.stats_json != NULL) {
        FILE *f = fopen(o.stats_json, "w");
        if (f != NULL) {
            ctrl_write_stats_json(&core, f);
            fclose(f);
        }
    }
    can_io_close(&io);
    ctrl_free(&core);
    return failed ? 1 : 0;
}
