/* The machine's real-time floor: a SCHED_FIFO sleeper pinned to one CPU wakes at every sample deadline
 * (clock_nanosleep, absolute) for a while and reports how late it woke. No Python, no bus, no work: what is
 * left is the kernel's and the hypervisor's share, the floor under any controller's latency on this machine.
 *
 * usage: rt_floor CPU RATE_HZ SECONDS PRIORITY
 * prints one JSON object: wakes, lateness p50/p99/p999/max [us], wakes later than 1, 2, 4, 8 periods,
 * and whether FIFO and the CPU were granted.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <sched.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static int cmp(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv) {
    if (argc != 5) {
        fprintf(stderr, "usage: %s CPU RATE_HZ SECONDS PRIORITY\n", argv[0]);
        return 2;
    }
    int cpu = atoi(argv[1]), prio = atoi(argv[4]);
    double rate = atof(argv[2]), seconds = atof(argv[3]);
    if (rate <= 0 || seconds <= 0 || rate * seconds > 1e8) {
        fprintf(stderr, "RATE_HZ and SECONDS must be positive, RATE_HZ*SECONDS at most 1e8\n");
        return 2;
    }
    cpu_set_t set;
    CPU_ZERO(&set);
    CPU_SET(cpu, &set);
    int cpu_ok = sched_setaffinity(0, sizeof set, &set) == 0;
    struct sched_param p = {.sched_priority = prio};
    int fifo_ok = prio > 0 && sched_setscheduler(0, SCHED_FIFO, &p) == 0;
    long n = (long)(rate * seconds), period_ns = (long)(1e9 / rate);
    double *late = malloc(sizeof(double) * (size_t)n);
    if (!late) return 1;
    long beyond[4] = {0, 0, 0, 0};
    struct timespec ts, now;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    for (long i = 0; i < n; i++) {
        ts.tv_nsec += period_ns;
        while (ts.tv_nsec >= 1000000000L) { ts.tv_nsec -= 1000000000L; ts.tv_sec++; }
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR) {}
        clock_gettime(CLOCK_MONOTONIC, &now);
        double l = (double)(now.tv_sec - ts.tv_sec) * 1e6 + (double)(now.tv_nsec - ts.tv_nsec) * 1e-3;
        late[i] = l;
        for (int k = 0; k < 4; k++)
            if (l > (double)(period_ns << k) * 1e-3) beyond[k]++;
    }
    qsort(late, (size_t)n, sizeof(double), cmp);
    printf("{\"cpu\": %d, \"rate_hz\": %g, \"seconds\": %g, \"fifo_granted\": %s, \"cpu_granted\": %s, "
           "\"wakes\": %ld, \"late_p50_us\": %.1f, \"late_p99_us\": %.1f, \"late_p999_us\": %.1f, "
           "\"late_max_us\": %.1f, \"later_than_periods\": {\"1\": %ld, \"2\": %ld, \"4\": %ld, \"8\": %ld}}\n",
           cpu, rate, seconds, fifo_ok ? "true" : "false", cpu_ok ? "true" : "false", n, late[n / 2],
           late[(long)(n * 0.99)], late[(long)(n * 0.999)], late[n - 1], beyond[0], beyond[1], beyond[2],
           beyond[3]);
    free(late);
    return 0;
}
