/*
 * harness2.c - a plain C FMI 2 CoSimulation importer (dlopen, no Python), used by the tests and the
 * benchmark: harness2 <lib.so> <guid> <steps> <dt_s> [name=value ...]
 * Sets inputs/parameters given as value-reference=value pairs, runs <steps> doSteps and prints
 * "t_s <t> vr<k> <value> ..." for every real value reference 1..8, "ns_per_step <x>" (wall clock) and
 * "cpu_ns_per_step <x>" (this process's CPU time, insensitive to other load on the machine).
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "fmi2FunctionTypes.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    va_list ap;
    (void)env;
    va_start(ap, message);
    fprintf(stderr, "[%s|%d|%s] ", name, (int)status, category);
    vfprintf(stderr, message, ap);
    fprintf(stderr, "\n");
    va_end(ap);
}

#define LOAD(T, name)                                                                    \
    T *name = (T *)dlsym(lib, #name);                                                    \
    if (!name) { fprintf(stderr, "missing symbol %s\n", #name); return 2; }

int main(int argc, char **argv) {
    void *lib;
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c;
    long steps, k;
    double dt, t = 0.0, v;
    unsigned vr;
    int i, nvr = 0;
    struct timespec t0, t1, c0, c1;
    if (argc < 5) { fprintf(stderr, "usage: harness2 lib.so guid steps dt_s [vr=value ...]\n"); return 2; }
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); return 2; }
    {
        LOAD(fmi2InstantiateTYPE, fmi2Instantiate)
        LOAD(fmi2SetupExperimentTYPE, fmi2SetupExperiment)
        LOAD(fmi2EnterInitializationModeTYPE, fmi2EnterInitializationMode)
        LOAD(fmi2ExitInitializationModeTYPE, fmi2ExitInitializationMode)
        LOAD(fmi2SetRealTYPE, fmi2SetReal)
        LOAD(fmi2GetRealTYPE, fmi2GetReal)
        LOAD(fmi2DoStepTYPE, fmi2DoStep)
        LOAD(fmi2TerminateTYPE, fmi2Terminate)
        LOAD(fmi2FreeInstanceTYPE, fmi2FreeInstance)
        steps = atol(argv[3]);
        dt = atof(argv[4]);
        c = fmi2Instantiate("harness", fmi2CoSimulation, argv[2], "", &cb, fmi2False, fmi2False);
        if (!c) { fprintf(stderr, "instantiate failed\n"); return 3; }
        if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) != fmi2OK) return 4;
        if (fmi2EnterInitializationMode(c) != fmi2OK) return 4;
        for (i = 5; i < argc; i++) {
            if (sscanf(argv[i], "%u=%lf", &vr, &v) != 2) return 5;
            if (fmi2SetReal(c, &vr, 1, &v) != fmi2OK) return 5;
        }
        if (fmi2ExitInitializationMode(c) != fmi2OK) return 4;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &c0);
        for (k = 0; k < steps; k++) {
            if (fmi2DoStep(c, (double)k * dt, dt, fmi2True) != fmi2OK) { fprintf(stderr, "doStep failed\n"); return 6; }
        }
        clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &c1);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        t = (double)steps * dt;
        printf("t_s %.17g\n", t);
        for (vr = 1; vr <= 8; vr++) {
            if (fmi2GetReal(c, &vr, 1, &v) == fmi2OK) printf("vr%u %.17g\n", vr, v);
        }
        printf("ns_per_step %.1f\n", ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / (double)(steps > 0 ? steps : 1));
        printf("cpu_ns_per_step %.1f\n",
               ((c1.tv_sec - c0.tv_sec) * 1e9 + (c1.tv_nsec - c0.tv_nsec)) / (double)(steps > 0 ? steps : 1));
        fmi2Terminate(c);
        fmi2FreeInstance(c);
    }
    dlclose(lib);
    nvr++;
    return 0;
}
