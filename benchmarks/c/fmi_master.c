/* A minimal FMI 2.0 co-simulation master in C, to time the plant FMU without any Python.
 *
 *   fmi_master <binary.so> <resource-uri> <guid> <omega rad/s> <steps> <h s> <mode> [tangent_reuse]
 *
 * mode 0: set 2 inputs + doStep(h) + get the 22 outputs per step (what a C master does at a
 * communication step h); mode 1: doStep(h) only; mode 2: one doStep over steps*h.
 * The instance starts on init_mode 1 (equilibrium + 0.06 c_r along the critical mode) at gamma
 * -8.75e13 and is settled for 0.3 s first. Prints the wall time per h of simulated time in ns
 * (median of 11 repeats).
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "fmi2Functions.h"

#define REPEATS 11

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)env; (void)name; (void)category;
    if (status > fmi2Warning) {
        va_list ap;
        va_start(ap, message);
        vfprintf(stderr, message, ap);
        va_end(ap);
        fputc('\n', stderr);
    }
}

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

#define LOAD(name) fmi2##name##TYPE *name = (fmi2##name##TYPE *)dlsym(so, "fmi2" #name); \
    if (!name) { fprintf(stderr, "missing fmi2" #name "\n"); return 2; }

int main(int argc, char **argv)
{
    if (argc != 8 && argc != 9) {
        fprintf(stderr, "usage: fmi_master so uri guid omega steps h mode [tangent_reuse]\n");
        return 2;
    }
    void *so = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!so) { fprintf(stderr, "%s\n", dlerror()); return 2; }
    LOAD(Instantiate) LOAD(SetupExperiment) LOAD(EnterInitializationMode) LOAD(ExitInitializationMode)
    LOAD(SetReal) LOAD(GetReal) LOAD(SetInteger) LOAD(DoStep) LOAD(FreeInstance)
    double omega = atof(argv[4]), h = atof(argv[6]);
    long steps = atol(argv[5]);
    int mode = atoi(argv[7]);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = Instantiate("bench", fmi2CoSimulation, argv[3], argv[2], &cb, fmi2False, fmi2False);
    if (!c) return 3;
    const fmi2ValueReference vr_par[3] = {0, 100, 101}, vr_mode = 0, vr_reuse = 3, vr_in[2] = {1, 2};
    const fmi2Real par[3] = {omega, -8.75e13, 0.06};
    const fmi2Integer init_mode = 1;
    fmi2ValueReference vr_out[22];
    for (int i = 0; i < 22; i++) vr_out[i] = 10 + i; /* 16 motions, 2 eps, 4 film forces */
    double in[2] = {0.01, -0.01}, out[22], t = 0.0, per[REPEATS];
    if (SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning) return 3;
    if (EnterInitializationMode(c) > fmi2Warning) return 3;
    if (SetReal(c, vr_par, 3, par) > fmi2Warning) return 3;
    if (SetInteger(c, &vr_mode, 1, &init_mode) > fmi2Warning) return 3;
    if (argc == 9) {
        const fmi2Integer reuse = atoi(argv[8]);
        if (SetInteger(c, &vr_reuse, 1, &reuse) > fmi2Warning) return 3;
    }
    if (ExitInitializationMode(c) > fmi2Warning) return 3;
    if (DoStep(c, t, 0.3, fmi2True) > fmi2Warning) return 4;
    t = 0.3;
    for (int r = 0; r < REPEATS; r++) {
        double t0 = now();
        if (mode == 2) {
            if (DoStep(c, t, steps * h, fmi2True) > fmi2Warning) return 4;
            t += steps * h;
        } else {
            for (long k = 0; k < steps; k++) {
                if (mode == 0 && SetReal(c, vr_in, 2, in) > fmi2Warning) return 4;
                if (DoStep(c, t, h, fmi2True) > fmi2Warning) return 4;
                t += h;
                if (mode == 0 && GetReal(c, vr_out, 22, out) > fmi2Warning) return 4;
            }
        }
        per[r] = (now() - t0) / steps;
    }
    qsort(per, REPEATS, sizeof per[0], cmp);
    printf("%.1f\n", per[REPEATS / 2] * 1e9);
    FreeInstance(c);
    return 0;
}
