/*
 * A plain FMI 2.0 co-simulation host in C, as a system-simulation tool would be: it loads an
 * extracted FMU's binary with dlopen, instantiates it, sets parameters, initialises, steps it at a
 * fixed communication step to a stop time, records Real outputs at every communication point, and
 * unloads it. Nothing of Python is involved on the host side, so a test that runs it shows what a
 * non-Python tool sees of an FMU (missing symbols, failed starts, aborts at unload).
 *
 * usage: fmi2_host [options] FMU_DIR
 *   FMU_DIR         an extracted FMU (holds modelDescription.xml, binaries/, resources/)
 *   -m MODEL_ID     model identifier (the binary is binaries/linux64/MODEL_ID.so)
 *   -g GUID         the model description's guid
 *   -n NAME         instance name (default "instance")
 *   -T STOP         stop time, s (default 1)
 *   -H STEP         communication step size, s (default 0.005); time k is k * STEP exactly
 *   -o VR           record this Real value reference (repeatable, in order)
 *   -r VR=VALUE     set a Real before initialisation (strtod: decimal or hex floats)
 *   -i VR=VALUE     set an Integer before initialisation
 *   -b VR=0|1       set a Boolean before initialisation
 *   -w FILE         write the record: per communication point, t then the outputs, as float64
 *   -u URI          resource location passed to fmi2Instantiate (default file://FMU_DIR/resources)
 *   -q              logging off (default on: FMU messages go to stderr)
 *   -k              keep the library loaded at exit (default: dlclose, as most tools do)
 *
 * exit status: 0 all calls fmi2OK and the library unloaded; 2 usage; 3 dlopen/dlsym failed;
 * 4 fmi2Instantiate returned NULL; 5 a call returned a status other than fmi2OK (it is named on
 * stderr); 6 the record file could not be written.
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2Functions.h"

#define MAX_ITEMS 1024

static const char *status_name(fmi2Status s) {
    static const char *names[] = {"fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal",
                                  "fmi2Pending"};
    return (s >= 0 && s <= 5) ? names[s] : "unknown status";
}

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env;
    va_list ap;
    fprintf(stderr, "[%s] %s %s: ", instance ? instance : "?", status_name(status),
            category ? category : "");
    va_start(ap, message);
    vfprintf(stderr, message ? message : "", ap);
    va_end(ap);
    fputc('\n', stderr);
}

static void usage(void) {
    fputs("usage: fmi2_host -m MODEL_ID -g GUID [-n NAME] [-T STOP] [-H STEP] [-o VR]... "
          "[-r VR=V]... [-i VR=V]... [-b VR=0|1]... [-w FILE] [-u URI] [-q] [-k] FMU_DIR\n", stderr);
    exit(2);
}

static int parse_assignment(const char *arg, fmi2ValueReference *vr, const char **value) {
    char *end;
    unsigned long v = strtoul(arg, &end, 10);
    if (end == arg || *end != '=') return 0;
    *vr = (fmi2ValueReference)v;
    *value = end + 1;
    return 1;
}

#define LOAD(var, name)                                                                   \
    do {                                                                                  \
        *(void **)(&var) = dlsym(lib, name);                                              \
        if (!var) {                                                                       \
            fprintf(stderr, "error: %s not found in %s: %s\n", name, libpath, dlerror()); \
            return 3;                                                                     \
        }                                                                                 \
    } while (0)

#define CALL(expr, what)                                                                  \
    do {                                                                                  \
        fmi2Status st_ = (expr);                                                          \
        if (st_ != fmi2OK) {                                                              \
            fprintf(stderr, "error: %s returned %s at t = %.9g s\n", what, status_name(st_), t); \
            return 5;                                                                     \
        }                                                                                 \
    } while (0)

int main(int argc, char **argv) {
    const char *model_id = NULL, *guid = NULL, *name = "instance", *out_path = NULL, *uri = NULL;
    double stop = 1.0, h = 0.005, t = 0.0;
    int logging = 1, keep_loaded = 0, opt;
    fmi2ValueReference outs[MAX_ITEMS], rvr[MAX_ITEMS], ivr[MAX_ITEMS], bvr[MAX_ITEMS];
    fmi2Real rval[MAX_ITEMS];
    fmi2Integer ival[MAX_ITEMS];
    fmi2Boolean bval[MAX_ITEMS];
    size_t nout = 0, nr = 0, ni = 0, nb = 0;
    const char *value;

    while ((opt = getopt(argc, argv, "m:g:n:T:H:o:r:i:b:w:u:qk")) != -1) {
        switch (opt) {
        case 'm': model_id = optarg; break;
        case 'g': guid = optarg; break;
        case 'n': name = optarg; break;
        case 'T': stop = strtod(optarg, NULL); break;
        case 'H': h = strtod(optarg, NULL); break;
        case 'o':
            if (nout == MAX_ITEMS) usage();
            outs[nout++] = (fmi2ValueReference)strtoul(optarg, NULL, 10);
            break;
        case 'r':
            if (nr == MAX_ITEMS || !parse_assignment(optarg, &rvr[nr], &value)) usage();
            rval[nr++] = strtod(value, NULL);
            break;
        case 'i':
            if (ni == MAX_ITEMS || !parse_assignment(optarg, &ivr[ni], &value)) usage();
            ival[ni++] = (fmi2Integer)strtol(value, NULL, 10);
            break;
        case 'b':
            if (nb == MAX_ITEMS || !parse_assignment(optarg, &bvr[nb], &value)) usage();
            bval[nb++] = strtol(value, NULL, 10) ? fmi2True : fmi2False;
            break;
        case 'w': out_path = optarg; break;
        case 'u': uri = optarg; break;
        case 'q': logging = 0; break;
        case 'k': keep_loaded = 1; break;
        default: usage();
        }
    }
    if (optind != argc - 1 || !model_id || !guid || !(h > 0.0)) usage();
    const char *dir = argv[optind];

    char libpath[4096], resources[4096];
    snprintf(libpath, sizeof libpath, "%s/binaries/linux64/%s.so", dir, model_id);
    snprintf(resources, sizeof resources, "file://%s/resources", dir);
    if (!uri) uri = resources;

    void *lib = dlopen(libpath, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "error: cannot load %s: %s\n", libpath, dlerror());
        return 3;
    }
    fmi2InstantiateTYPE *instantiate;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2SetRealTYPE *set_real;
    fmi2SetIntegerTYPE *set_integer;
    fmi2SetBooleanTYPE *set_boolean;
    fmi2GetRealTYPE *get_real;
    fmi2DoStepTYPE *do_step;
    fmi2TerminateTYPE *terminate;
    fmi2FreeInstanceTYPE *free_instance;
    LOAD(instantiate, "fmi2Instantiate");
    LOAD(setup, "fmi2SetupExperiment");
    LOAD(enter_init, "fmi2EnterInitializationMode");
    LOAD(exit_init, "fmi2ExitInitializationMode");
    LOAD(set_real, "fmi2SetReal");
    LOAD(set_integer, "fmi2SetInteger");
    LOAD(set_boolean, "fmi2SetBoolean");
    LOAD(get_real, "fmi2GetReal");
    LOAD(do_step, "fmi2DoStep");
    LOAD(terminate, "fmi2Terminate");
    LOAD(free_instance, "fmi2FreeInstance");

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate(name, fmi2CoSimulation, guid, uri, &callbacks, fmi2False,
                                  logging ? fmi2True : fmi2False);
    if (!c) {
        fprintf(stderr, "error: fmi2Instantiate returned NULL\n");
        return 4;
    }
    FILE *out = NULL;
    if (out_path && !(out = fopen(out_path, "wb"))) {
        fprintf(stderr, "error: cannot write %s\n", out_path);
        return 6;
    }
    long nsteps = (long)(stop / h + 0.5);
    fmi2Real row[MAX_ITEMS + 1];

    CALL(setup(c, fmi2False, 0.0, 0.0, fmi2True, nsteps * h), "fmi2SetupExperiment");
    CALL(enter_init(c), "fmi2EnterInitializationMode");
    if (nr) CALL(set_real(c, rvr, nr, rval), "fmi2SetReal (parameters)");
    if (ni) CALL(set_integer(c, ivr, ni, ival), "fmi2SetInteger (parameters)");
    if (nb) CALL(set_boolean(c, bvr, nb, bval), "fmi2SetBoolean (parameters)");
    CALL(exit_init(c), "fmi2ExitInitializationMode");
    for (long k = 0;; ++k) {
        t = k * h;
        if (nout) CALL(get_real(c, outs, nout, row + 1), "fmi2GetReal");
        row[0] = t;
        if (out && fwrite(row, sizeof(fmi2Real), nout + 1, out) != nout + 1) {
            fprintf(stderr, "error: cannot write %s\n", out_path);
            return 6;
        }
        if (k == nsteps) break;
        CALL(do_step(c, t, h, fmi2True), "fmi2DoStep");
    }
    CALL(terminate(c), "fmi2Terminate");
    free_instance(c);
    if (out && fclose(out) != 0) {
        fprintf(stderr, "error: cannot write %s\n", out_path);
        return 6;
    }
    if (!keep_loaded && dlclose(lib) != 0) {
        fprintf(stderr, "error: dlclose: %s\n", dlerror());
        return 3;
    }
    return 0;
}
