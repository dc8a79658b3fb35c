/*
 * The FMI 2.0 co-simulation plumbing of every native estimator FMU, written once (as Reference-FMUs
 * keeps its FMI plumbing apart from its models). It owns the instance: the variable values by value
 * reference (one double array: Reals, and Integers and Booleans as whole numbers), the call-sequence
 * state, the logger, and the model's state block with a copy of it to undo a refused step. It checks
 * every argument and the state of every call, and reaches the model only through MODEL_INTERFACE
 * (model.h). Memory is allocated in fmi2Instantiate only.
 *
 * Status discipline: a NULL or bad argument, an unknown value reference, a call in the wrong state
 * or an unsupported call returns fmi2Error with a log message naming the call and the argument; a
 * refused fmi2DoStep (bad input, a step size beyond (0, MAX_STEP], a numerical failure, or a step whose
 * outputs would not be finite) returns fmi2Discard and changes nothing; a parameter outside its valid
 * range (param_rules.h, generated from the Python twin's declarations) fails fmi2ExitInitializationMode
 * with fmi2Error, each bad one logged with its range, after which every step is fmi2Error until fmi2Reset. FMU state (get/set/serialize) is not supported
 * (canGetAndSetFMUstate = false).
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "model.h"
#include "param_rules.h"
#include "variables.h"

typedef enum { ST_INSTANTIATED, ST_INIT_MODE, ST_STEP_COMPLETE, ST_TERMINATED } CallState;

typedef struct {
    char *name;
    fmi2CallbackFunctions cb;
    int logging_on;
    CallState state;
    int failed;           /* a bad parameter or a numerical failure: every step is refused */
    char failure[512];    /* why */
    double time;          /* the last communication point reached, s */
    double v[N_VARS];     /* every variable's value, by value reference */
    double saved[N_VARS]; /* v before the step being made */
    void *model;          /* the model's state (MODEL_INTERFACE.state_size bytes) */
    void *model_saved;    /* the same before the step being made */
    char msg[512];
} Instance;

/* The FMI 2.0 logger callback, errors and warnings always, the rest with logging on. */
static void log_msg(Instance *in, fmi2Status status, const char *category, const char *fmt, ...) {
    char text[1400];
    va_list ap;
    if (!in || !in->cb.logger) return;
    if (status == fmi2OK && !in->logging_on) return;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    /* the text is the message itself (a Python host's logger cannot read variadic arguments); a '%' in
     * it is doubled so that a host formatting the message prints it as is */
    char escaped[2 * sizeof text];
    size_t k = 0;
    for (const char *p = text; *p && k + 2 < sizeof escaped; ++p) {
        if (*p == '%') escaped[k++] = '%';
        escaped[k++] = *p;
    }
    escaped[k] = '\0';
    in->cb.logger(in->cb.componentEnvironment, in->name, status, category, escaped);
}

#define LOG_ERROR(in, ...) log_msg((in), fmi2Error, "logStatusError", __VA_ARGS__)

/* The FMI 2.0 co-simulation states by name. */
static const char *state_name(CallState s) {
    static const char *names[] = {"instantiated", "initialization mode", "step complete", "terminated"};
    return names[s];
}

#define MASK(s) (1u << (s))
/* The call is allowed in one of the states of the mask (FMI 2.0): else fmi2Error, logged. */
static int allowed(Instance *in, const char *call, unsigned mask) {
    if (mask & MASK(in->state)) return 1;
    LOG_ERROR(in, "[%s] %s called in state '%s'", in->name, call, state_name(in->state));
    return 0;
}

/* FMI 2.0 array arguments: vr and value are not NULL when nvr > 0. */
static int check_array(Instance *in, const char *call, const void *vr, size_t nvr, const void *value) {
    if (nvr > 0 && !vr) {
        LOG_ERROR(in, "[%s] %s: vr is NULL with nvr = %zu", in->name, call, nvr);
        return 0;
    }
    if (nvr > 0 && !value) {
        LOG_ERROR(in, "[%s] %s: value is NULL with nvr = %zu", in->name, call, nvr);
        return 0;
    }
    return 1;
}

/* A value reference of this FMU (FMI 2.0) and of the type of the call. */
static int check_vr(Instance *in, const char *call, fmi2ValueReference vr, VarType type) {
    static const char *types[] = {"Real", "Integer", "Boolean"};
    if (vr >= N_VARS) {
        LOG_ERROR(in, "[%s] %s: value reference %u is not a variable of %s", in->name, call, vr, MODEL_IDENTIFIER);
        return 0;
    }
    if (VARIABLES[vr].type != type) {
        LOG_ERROR(in, "[%s] %s: value reference %u (%s) is not a %s variable", in->name, call, vr,
                  VARIABLES[vr].name, types[type]);
        return 0;
    }
    return 1;
}

/* Who may be set when (FMI 2.0): inputs always (after instantiation), fixed parameters and outputs with
 * initial="exact" before the end of initialisation (an output's value is then overwritten by the
 * model's start), other outputs never. */
static int check_settable(Instance *in, const char *call, fmi2ValueReference vr) {
    const VariableInfo *var = &VARIABLES[vr];
    const int before_end = in->state == ST_INSTANTIATED || in->state == ST_INIT_MODE;
    if (var->causality == VC_OUTPUT && var->initial_set && before_end) return 1; /* FMI 2.0: initial="exact" */
    if (var->causality == VC_OUTPUT || var->causality == VC_LOCAL) {
        LOG_ERROR(in, "[%s] %s: %s (value reference %u) is an output and cannot be set", in->name, call, var->name,
                  vr);
        return 0;
    }
    if (var->causality == VC_PARAMETER && in->state != ST_INSTANTIATED && in->state != ST_INIT_MODE) {
        LOG_ERROR(in, "[%s] %s: %s (value reference %u) is a fixed parameter and cannot be set in state '%s'",
                  in->name, call, var->name, vr, state_name(in->state));
        return 0;
    }
    return 1;
}

/* The state after fmi2Instantiate and fmi2Reset (FMI 2.0): start values, no model state. */
static void set_start_values(Instance *in) {
    for (size_t i = 0; i < N_VARS; ++i) in->v[i] = VARIABLES[i].start;
    memset(in->model, 0, MODEL_INTERFACE.state_size);
    in->failed = 0;
    in->failure[0] = '\0';
    in->time = 0.0;
    in->state = ST_INSTANTIATED;
}

/* -- common functions ------------------------------------------------------------------------------- */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    Instance *in = c;
    if (!in) return fmi2Error;
    if (nCategories > 0 && !categories) {
        LOG_ERROR(in, "[%s] fmi2SetDebugLogging: categories is NULL with nCategories = %zu", in->name, nCategories);
        return fmi2Error;
    }
    for (size_t i = 0; i < nCategories; ++i) {
        size_t k = 0;
        while (k < N_LOG_CATEGORIES && !(categories[i] && strcmp(categories[i], LOG_CATEGORIES[k]) == 0)) ++k;
        if (k == N_LOG_CATEGORIES) {
            LOG_ERROR(in, "[%s] fmi2SetDebugLogging: unknown log category '%s' (categories[%zu])", in->name,
                      categories[i] ? categories[i] : "(NULL)", i);
            return fmi2Error;
        }
    }
    in->logging_on = loggingOn != fmi2False;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    (void)visible;
    if (!functions) return NULL;
    Instance tmp = {0};
    tmp.cb = *functions;
    tmp.name = (char *)(instanceName ? instanceName : "?");
    if (!instanceName || !*instanceName) {
        log_msg(&tmp, fmi2Error, "logStatusError", "fmi2Instantiate: instanceName is NULL or empty");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        log_msg(&tmp, fmi2Error, "logStatusError", "[%s] fmi2Instantiate: fmuType %d is not fmi2CoSimulation",
                instanceName, (int)fmuType);
        return NULL;
    }
    /* nothing is read from the resources, but the location must be what FMI 2.0 says it is: a file: URI */
    if (!fmuResourceLocation || strncmp(fmuResourceLocation, "file:", 5) != 0) {
        log_msg(&tmp, fmi2Error, "logStatusError",
                "[%s] fmi2Instantiate: fmuResourceLocation '%s' is not a file: URI of a local folder (file:///...)",
                instanceName, fmuResourceLocation ? fmuResourceLocation : "(NULL)");
        return NULL;
    }
    if (!fmuGUID || strcmp(fmuGUID, MODEL_GUID) != 0) {
        log_msg(&tmp, fmi2Error, "logStatusError", "[%s] fmi2Instantiate: fmuGUID %s is not %s's (%s)", instanceName,
                fmuGUID ? fmuGUID : "(NULL)", MODEL_IDENTIFIER, MODEL_GUID);
        return NULL;
    }
    /* this FMU does not need the host's memory functions (canNotUseMemoryManagementFunctions) */
    const size_t name_len = strlen(instanceName) + 1, ss = MODEL_INTERFACE.state_size;
    char *block = calloc(1, sizeof(Instance) + 2 * ss + name_len);
    if (!block) {
        log_msg(&tmp, fmi2Fatal, "logStatusFatal", "[%s] fmi2Instantiate: out of memory", instanceName);
        return NULL;
    }
    Instance *in = (Instance *)block;
    in->cb = *functions;
    in->model = block + sizeof(Instance);
    in->model_saved = block + sizeof(Instance) + ss;
    in->name = block + sizeof(Instance) + 2 * ss;
    memcpy(in->name, instanceName, name_len);
    in->logging_on = loggingOn != fmi2False;
    set_start_values(in);
    return in;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Instance *in = c;
    (void)toleranceDefined;
    (void)tolerance;
    if (!in) return fmi2Error;
    if (!allowed(in, "fmi2SetupExperiment", MASK(ST_INSTANTIATED))) return fmi2Error;
    if (!isfinite(startTime) || (stopTimeDefined && !(stopTime >= startTime))) {
        LOG_ERROR(in, "[%s] fmi2SetupExperiment: startTime %g, stopTime %g is not an interval", in->name, startTime,
                  stopTime);
        return fmi2Error;
    }
    in->time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *in = c;
    if (!in) return fmi2Error;
    if (!allowed(in, "fmi2EnterInitializationMode", MASK(ST_INSTANTIATED))) return fmi2Error;
    in->state = ST_INIT_MODE;
    return fmi2OK;
}

/* lct_common.ranges Interval._ok: a parameter value within its declared range (FMI 2.0 parameter). */
static int interval_ok(const ParamRule *r, double x) {
    if (!isfinite(x)) return 0;
    if (r->integer && x != floor(x)) return 0;
    const int lo_ok = r->lo_open ? x > r->lo : x >= r->lo;
    const int hi_ok = r->hi_open ? x < r->hi : x <= r->hi;
    return lo_ok && hi_ok;
}

/* FMI 2.0 parameter check: one element under the rule's inner range (Interval or Choice); OrPreset: a negative finite value too. */
static int element_ok(const ParamRule *r, double x) {
    if (r->or_preset && isfinite(x) && x < 0.0) return 1;
    if (r->kind == RULE_CHOICE) {
        for (int k = 0; k < r->n_choices; ++k)
            if (x == r->choices[k]) return 1;
        return 0;
    }
    return interval_ok(r, x);
}

/* The values of an FMI 2.0 parameter as the message shows them: one number, or [a, b, ...]. */
static void format_values(const double *x, size_t n, char *out, size_t size) {
    if (n == 1) {
        snprintf(out, size, "%.17g", x[0]);
        return;
    }
    size_t k = (size_t)snprintf(out, size, "[");
    for (size_t i = 0; i < n && k < size; ++i) k += (size_t)snprintf(out + k, size - k, "%s%.17g", i ? ", " : "", x[i]);
    if (k < size) snprintf(out + k, size - k, "]");
}

/* lct_common.ranges.check (an FMI 2.0 parameter): 1 if the parameter is valid, else 0 with the message "parameter NAME = VALUE
 * is invalid; valid: RANGE" in msg. */
static int parameter_ok(const ParamRule *r, const double *v, char *msg, size_t size) {
    const double *x = v + r->vr;
    char shown[400], why[460];
    format_values(x, r->n, shown, sizeof shown);
    if (r->kind == RULE_QUATERNION) {
        int finite = 1;
        for (size_t i = 0; i < r->n; ++i) finite = finite && isfinite(x[i]);
        const double norm = finite ? hypot(hypot(x[0], x[1]), hypot(x[2], x[3])) : 0.0; /* no overflow */
        if (finite && norm >= r->lo && norm <= r->hi) return 1;
        if (finite)
            snprintf(why, sizeof why, "%s (norm %.9g)", shown, norm);
        else
            snprintf(why, sizeof why, "%s (not finite)", shown);
    } else {
        size_t bad = r->n;
        for (size_t i = 0; i < r->n && bad == r->n; ++i)
            if (!element_ok(r, x[i])) bad = i;
        if (bad == r->n) return 1;
        if (r->n > 1)
            snprintf(why, sizeof why, "%s (element %zu)", shown, bad + 1);
        else
            snprintf(why, sizeof why, "%s", shown);
    }
    snprintf(msg, size, "parameter %s = %s is invalid; valid: %s", r->name, why, r->text);
    return 0;
}

/* Every FMI 2.0 parameter against its valid range, as the Python twin checks them when initialisation ends:
 * each bad one logged; the first (and how many more) kept as the instance's failure. 1 if all valid. */
static int parameters_valid(Instance *in) {
    int bad = 0;
    char msg[sizeof in->failure];
    for (size_t k = 0; k < N_PARAM_RULES; ++k) {
        if (parameter_ok(&PARAM_RULES[k], in->v, msg, sizeof msg)) continue;
        LOG_ERROR(in, "[%s] %s", in->name, msg);
        if (bad++ == 0) memcpy(in->failure, msg, sizeof in->failure);
    }
    if (bad > 1) {
        const size_t k = strlen(in->failure);
        snprintf(in->failure + k, sizeof in->failure - k, " (and %d more)", bad - 1);
    }
    return bad == 0;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *in = c;
    if (!in) return fmi2Error;
    if (!allowed(in, "fmi2ExitInitializationMode", MASK(ST_INIT_MODE))) return fmi2Error;
    in->state = ST_STEP_COMPLETE;
    in->msg[0] = '\0';
    if (!parameters_valid(in)) {
        in->failed = 1;
        return fmi2Error;
    }
    if (MODEL_INTERFACE.start(in->model, in->v, in->msg, sizeof in->msg) != MODEL_OK) {
        in->failed = 1;
        memcpy(in->failure, in->msg, sizeof in->failure);
        LOG_ERROR(in, "[%s] fmi2ExitInitializationMode: %s", in->name, in->msg);
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Instance *in = c;
    if (!in) return fmi2Error;
    if (!allowed(in, "fmi2Terminate", MASK(ST_STEP_COMPLETE))) return fmi2Error;
    in->state = ST_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *in = c;
    if (!in) return fmi2Error;
    set_start_values(in);
    return fmi2OK;
}

/* -- values ------------------------------------------------------------------------------------------- */
#define GET_MASK (MASK(ST_INIT_MODE) | MASK(ST_STEP_COMPLETE) | MASK(ST_TERMINATED))
#define SET_MASK (MASK(ST_INSTANTIATED) | MASK(ST_INIT_MODE) | MASK(ST_STEP_COMPLETE))

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    Instance *in = c;
    if (!in) return fmi2Error;
    if (!allowed(in, "fmi2GetReal", GET_MASK) || !check_array(in, "fmi2GetReal", vr, nvr, value)) return fmi2Error;
    for (size_t i = 0; i < nvr; ++i) {
        if (!check_vr(in, "fmi2GetReal", vr[i], VT_REAL)) return fmi2Error;
        value[i] = in->v[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    Instance *in = c;
    if (!in) return fmi2Error;
    if (!allowed(in, "fmi2GetInteger", GET_MASK) || !check_array(in, "fmi2GetInteger", vr, nvr, value))
        return fmi2Error;
    for (size_t i = 0; i < nvr; ++i) {
        if (!check_vr(in, "fmi2GetInteger", vr[i], VT_INTEGER)) return fmi2Error;
        value[i] = (fmi2Integer)in->v[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    Instance *in = c;
    if (!in) return fmi2Error;
    if (!allowed(in, "fmi2GetBoolean", GET_MASK) || !check_array(in, "fmi2GetBoolean", vr, nvr, value))
        return fmi2Error;
    for (size_t i = 0; i < nvr; ++i) {
        if (!check_vr(in, "fmi2GetBoolean", vr[i], VT_BOOLEAN)) return fmi2Error;
        value[i] = in->v[vr[i]] != 0.0 ? fmi2True : fmi2False;
    }
    return fmi2OK;
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    Instance *in = c;
    if (!in) return fmi2Error;
    if (!allowed(in, "fmi2GetString", GET_MASK) || !check_array(in, "fmi2GetString", vr, nvr, value)) return fmi2Error;
    if (nvr > 0) {
        LOG_ERROR(in, "[%s] fmi2GetString: value reference %u: %s has no String variables", in->name, vr[0],
                  MODEL_IDENTIFIER);
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    Instance *in = c;
    if (!in) return fmi2Error;
    if (!allowed(in, "fmi2SetReal", SET_MASK) || !check_array(in, "fmi2SetReal", vr, nvr, value)) return fmi2Error;
    for (size_t i = 0; i < nvr; ++i)  /* all checked before any is set: a refused call changes nothing */
        if (!check_vr(in, "fmi2SetReal", vr[i], VT_REAL) || !check_settable(in, "fmi2SetReal", vr[i]))
            return fmi2Error;
    for (size_t i = 0; i < nvr; ++i) in->v[vr[i]] = value[i];
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    Instance *in = c;
    if (!in) return fmi2Error;
    if (!allowed(in, "fmi2SetInteger", SET_MASK) || !check_array(in, "fmi2SetInteger", vr, nvr, value))
        return fmi2Error;
    for (size_t i = 0; i < nvr; ++i)
        if (!check_vr(in, "fmi2SetInteger", vr[i], VT_INTEGER) || !check_settable(in, "fmi2SetInteger", vr[i]))
            return fmi2Error;
    for (size_t i = 0; i < nvr; ++i) in->v[vr[i]] = (double)value[i];
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    Instance *in = c;
    if (!in) return fmi2Error;
    if (!allowed(in, "fmi2SetBoolean", SET_MASK) || !check_array(in, "fmi2SetBoolean", vr, nvr, value))
        return fmi2Error;
    for (size_t i = 0; i < nvr; ++i)
        if (!check_vr(in, "fmi2SetBoolean", vr[i], VT_BOOLEAN) || !check_settable(in, "fmi2SetBoolean", vr[i]))
            return fmi2Error;
    for (size_t i = 0; i < nvr; ++i) in->v[vr[i]] = value[i] != fmi2False ? 1.0 : 0.0;
    return fmi2OK;
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    Instance *in = c;
    if (!in) return fmi2Error;
    if (!allowed(in, "fmi2SetString", SET_MASK) || !check_array(in, "fmi2SetString", vr, nvr, value)) return fmi2Error;
    if (nvr > 0) {
        LOG_ERROR(in, "[%s] fmi2SetString: value reference %u: %s has no String variables", in->name, vr[0],
                  MODEL_IDENTIFIER);
        return fmi2Error;
    }
    return fmi2OK;
}

/* -- unsupported: FMU state, derivatives, asynchronous steps ----------------------------------------- */
/* A call of a capability the model description declares absent (FMI 2.0). */
static fmi2Status unsupported(fmi2Component c, const char *call, const char *why) {
    Instance *in = c;
    if (!in) return fmi2Error;
    LOG_ERROR(in, "[%s] %s is not supported (%s)", in->name, call, why);
    return fmi2Error;
}

#define NO_STATE "canGetAndSetFMUstate = false"
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return unsupported(c, "fmi2GetFMUstate", NO_STATE);
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    (void)s;
    return unsupported(c, "fmi2SetFMUstate", NO_STATE);
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return unsupported(c, "fmi2FreeFMUstate", NO_STATE);
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) {
    (void)s;
    (void)n;
    return unsupported(c, "fmi2SerializedFMUstateSize", "canSerializeFMUstate = false");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) {
    (void)s;
    (void)b;
    (void)n;
    return unsupported(c, "fmi2SerializeFMUstate", "canSerializeFMUstate = false");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) {
    (void)b;
    (void)n;
    (void)s;
    return unsupported(c, "fmi2DeSerializeFMUstate", "canSerializeFMUstate = false");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz, const fmi2Real du[], fmi2Real dz[]) {
    (void)u;
    (void)nu;
    (void)z;
    (void)nz;
    (void)du;
    (void)dz;
    return unsupported(c, "fmi2GetDirectionalDerivative", "providesDirectionalDerivative = false");
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives", "canInterpolateInputs = false");
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder = 0");
}
fmi2Status fmi2CancelStep(fmi2Component c) {
    return unsupported(c, "fmi2CancelStep", "fmi2DoStep never returns fmi2Pending");
}

/* -- stepping ------------------------------------------------------------------------------------------ */
/* Never a non-finite output behind fmi2OK: the step is refused instead (FMI 2.0 fmi2Discard). */
static int outputs_finite(const Instance *in, const char **bad) {
    for (size_t vr = 0; vr < N_VARS; ++vr)
        if (VARIABLES[vr].causality == VC_OUTPUT && !isfinite(in->v[vr])) {
            *bad = VARIABLES[vr].name;
            return 0;
        }
    return 1;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Instance *in = c;
    const double t = currentCommunicationPoint;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!in) return fmi2Error;
    if (!allowed(in, "fmi2DoStep", MASK(ST_STEP_COMPLETE))) return fmi2Error;
    if (in->failed) {
        /* FMI 2.0: after fmi2ExitInitializationMode returned fmi2Error only fmi2Get*, fmi2Reset and
         * fmi2FreeInstance are allowed, so a step is an error (as the Python twin's binary answers) */
        LOG_ERROR(in, "[%s] the instance cannot step: %s; set valid parameters and reset it, or free it at t = %.6f s",
                  in->name, in->failure, t);
        return fmi2Error;
    }
    memcpy(in->saved, in->v, sizeof in->v);
    memcpy(in->model_saved, in->model, MODEL_INTERFACE.state_size);
    in->msg[0] = '\0';
    const int rc = MODEL_INTERFACE.step(in->model, in->v, communicationStepSize, in->msg, sizeof in->msg);
    const char *bad = NULL;
    if (rc >= 0 && !outputs_finite(in, &bad))
        snprintf(in->msg, sizeof in->msg, "the step would give a non-finite output %s; step refused", bad);
    if (rc < 0 || bad) {
        /* nothing changes: the values and the state as before the call */
        memcpy(in->v, in->saved, sizeof in->v);
        memcpy(in->model, in->model_saved, MODEL_INTERFACE.state_size);
        /* a numerical failure inside the step refuses that step only, as an exception in the Python twin's
         * step does: the instance stays usable */
        LOG_ERROR(in, "[%s] %s at t = %.6f s", in->name, in->msg, t);
        return fmi2Discard;
    }
    if (rc == MODEL_WARNING) log_msg(in, fmi2Warning, "logStatusWarning", "[%s] %s at t = %.6f s", in->name, in->msg, t);
    in->time = t + communicationStepSize;
    return fmi2OK;
}

/* -- status (FMI 2.0: there are no asynchronous steps, so only the last successful time and "terminated"
 * are known; the other kinds are fmi2Discard, as for the Python twins) ----------------------------- */
#define STATUS_MASK (MASK(ST_STEP_COMPLETE) | MASK(ST_TERMINATED))
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    Instance *in = c;
    (void)s;
    (void)value;
    if (!in || !allowed(in, "fmi2GetStatus", STATUS_MASK)) return fmi2Error;
    return fmi2Discard;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *in = c;
    if (!in || !allowed(in, "fmi2GetRealStatus", STATUS_MASK)) return fmi2Error;
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    if (!value) {
        LOG_ERROR(in, "[%s] fmi2GetRealStatus: value is NULL", in->name);
        return fmi2Error;
    }
    *value = in->time;
    return fmi2OK;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    Instance *in = c;
    (void)s;
    (void)value;
    if (!in || !allowed(in, "fmi2GetIntegerStatus", STATUS_MASK)) return fmi2Error;
    return fmi2Discard;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    Instance *in = c;
    if (!in || !allowed(in, "fmi2GetBooleanStatus", STATUS_MASK)) return fmi2Error;
    if (s != fmi2Terminated) return fmi2Discard;
    if (!value) {
        LOG_ERROR(in, "[%s] fmi2GetBooleanStatus: value is NULL", in->name);
        return fmi2Error;
    }
    *value = fmi2False; /* the model never asks to end the simulation */
    return fmi2OK;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    Instance *in = c;
    (void)s;
    (void)value;
    if (!in || !allowed(in, "fmi2GetStringStatus", STATUS_MASK)) return fmi2Error;
    return fmi2Discard;
}
