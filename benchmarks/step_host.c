/* The per-step cost of one FMU called from C (no Python on the host side), for bench_native.py.
 *
 * usage: step_host LIB GUID RESOURCE_URI STEPS WARM INPUTS.bin COUNT_VR IN_VRS OUT_VRS
 *   LIB          the FMU's binaries/linux64/<id>.so
 *   INPUTS.bin   200 rows of the Real inputs (float64, IN_VRS order); row k % 200 feeds step k
 *   COUNT_VR     the Integer input adcs_count (set to 1 + k / 200 at step k)
 *   IN_VRS, OUT_VRS  comma-separated value references
 * Each step: fmi2SetReal (all inputs), fmi2SetInteger (adcs_count), fmi2DoStep, fmi2GetReal (all
 * Real outputs), as the master and bench_native.py's Python loop do. Prints one line:
 *   cpu_us_per_step wall_us_per_step cpu_us_per_step_without_doStep
 * (CPU time of the process, then wall time, then the same loop without fmi2DoStep). */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "fmi2Functions.h"

#define ROWS 200
#define MAXV 256

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                   fmi2String message, ...) {
    (void)env; (void)instance; (void)status; (void)category; (void)message;
}

static int parse_list(const char *s, fmi2ValueReference *out) {
    int n = 0;
    char *end;
    while (*s && n < MAXV) {
        out[n++] = (fmi2ValueReference)strtoul(s, &end, 10);
        s = *end == ',' ? end + 1 : end;
        if (end == s && *s) return -1;
    }
    return n;
}

static double now(clockid_t c) {
    struct timespec ts;
    clock_gettime(c, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

#define SYM(T, name)                                                            \
    T name = (T)dlsym(lib, #name);                                              \
    if (!name) { fprintf(stderr, "missing %s\n", #name); return 3; }

int main(int argc, char **argv) {
    if (argc != 10) { fputs("usage: step_host LIB GUID URI STEPS WARM INPUTS.bin COUNT_VR IN_VRS OUT_VRS\n", stderr); return 2; }
    void *lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "%s\n", dlerror()); return 3; }
    SYM(fmi2InstantiateTYPE *, fmi2Instantiate)
    SYM(fmi2SetupExperimentTYPE *, fmi2SetupExperiment)
    SYM(fmi2EnterInitializationModeTYPE *, fmi2EnterInitializationMode)
    SYM(fmi2ExitInitializationModeTYPE *, fmi2ExitInitializationMode)
    SYM(fmi2SetRealTYPE *, fmi2SetReal)
    SYM(fmi2SetIntegerTYPE *, fmi2SetInteger)
    SYM(fmi2GetRealTYPE *, fmi2GetReal)
    SYM(fmi2DoStepTYPE *, fmi2DoStep)
    const long steps = atol(argv[4]), warm = atol(argv[5]);
    const fmi2ValueReference count_vr = (fmi2ValueReference)strtoul(argv[7], NULL, 10);
    fmi2ValueReference in_vr[MAXV], out_vr[MAXV];
    const int ni = parse_list(argv[8], in_vr), no = parse_list(argv[9], out_vr);
    if (ni <= 0 || no <= 0) return 2;
    static double rows[ROWS][MAXV];
    FILE *f = fopen(argv[6], "rb");
    if (!f) return 2;
    for (int r = 0; r < ROWS; ++r)
        if (fread(rows[r], sizeof(double), (size_t)ni, f) != (size_t)ni) return 2;
    fclose(f);
    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    fmi2Component c = fmi2Instantiate("bench", fmi2CoSimulation, argv[2], argv[3], &cb, fmi2False, fmi2False);
    if (!c) { fputs("fmi2Instantiate returned NULL\n", stderr); return 4; }
    if (fmi2SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0) || fmi2EnterInitializationMode(c) ||
        fmi2ExitInitializationMode(c)) return 5;
    const double h = 0.005;
    double out[MAXV];
    fmi2Integer cnt;
    double cpu = 0.0, wall = 0.0, io = 0.0;
    for (int pass = 0; pass < 2; ++pass) {            /* 0: with doStep, 1: the same calls without it */
        const long first = pass == 0 ? 0 : warm + steps;
        const long n = pass == 0 ? warm + steps : steps;
        double c0 = 0.0, w0 = 0.0;
        for (long k = first; k < first + n; ++k) {
            if (pass == 0 && k == warm) { c0 = now(CLOCK_PROCESS_CPUTIME_ID); w0 = now(CLOCK_MONOTONIC); }
            if (pass == 1 && k == first) c0 = now(CLOCK_PROCESS_CPUTIME_ID);
            if (fmi2SetReal(c, in_vr, (size_t)ni, rows[k % ROWS]) > fmi2Warning) return 5;
            cnt = (fmi2Integer)(1 + k / ROWS);
            if (fmi2SetInteger(c, &count_vr, 1, &cnt) > fmi2Warning) return 5;
            if (pass == 0 && fmi2DoStep(c, (double)k * h, h, fmi2True) > fmi2Warning) return 5;
            if (fmi2GetReal(c, out_vr, (size_t)no, out) > fmi2Warning) return 5;
        }
        if (pass == 0) {
            cpu = now(CLOCK_PROCESS_CPUTIME_ID) - c0;
            wall = now(CLOCK_MONOTONIC) - w0;
        } else {
            io = now(CLOCK_PROCESS_CPUTIME_ID) - c0;
        }
    }
    printf("%.4f %.4f %.4f\n", cpu / (double)steps * 1e6, wall / (double)steps * 1e6, io / (double)steps * 1e6);
    fflush(stdout);
    _exit(0);   /* no teardown: the Python FMUs' exit-time teardown is not what is measured */
}
