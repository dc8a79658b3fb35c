/*
 * The FMI 2.0 co-simulation binary of the project's Python FMUs, written from the FMI 2.0 standard.
 *
 * Each Python FMU carries this library as binaries/linux64/<modelIdentifier>.so in place of the
 * generic one pythonfmu ships. The model itself is unchanged: a pythonfmu ``Fmi2Slave`` subclass in
 * the FMU's resources/ (its module named in resources/slavemodule.txt), called through its Python
 * API (``do_step``, ``get_real``, ``set_real``, ..., ``log_queue``). What this library adds:
 *
 * - every argument is checked here, in C, before Python is called: unknown value references, a
 *   reference of another type, a variable that may not be set in the current state, NULL arrays,
 *   calls in the wrong state and unsupported functions return fmi2Error with a log message naming
 *   the call and the argument, and change nothing;
 * - a Python exception never escapes: it becomes fmi2Error with its traceback logged, and the
 *   instance enters the error state (only fmi2Get*, fmi2Reset and fmi2FreeInstance are then
 *   allowed, as the standard says); objects are released exactly once;
 * - ``exit_initialization_mode()`` returning False is fmi2Error (the slave has logged why);
 *   ``do_step()`` returning False is a refused step, fmi2Discard, after which the instance is as
 *   before the call and may step again;
 * - fmi2GetFMUstate and the other state functions return fmi2Error: the model description
 *   declares canGetAndSetFMUstate = canSerializeFMUstate = false;
 * - outside a Python process it starts the interpreter itself (libpython is linked with an rpath,
 *   its symbols are made global for numpy's extension modules, so no LD_PRELOAD is needed;
 *   PYTHONHOME defaults to the prefix of the Python the FMU was built with), never installs signal
 *   handlers and never finalises the interpreter (the library is marked nodelete), so a host may
 *   unload and load FMUs again; every reference it takes is released once (pythonfmu 0.7.0's
 *   loader releases the borrowed PyModule_GetDict() of the slave module at each instantiation,
 *   and finalising that damaged heap is the abort at exit non-Python hosts saw);
 * - a bundled module whose file is gone (a host deleted an FMU's extraction folder) is never
 *   reused: it is imported again from the FMU being instantiated, so FMUs of one build load one
 *   after another in any order and share one interpreter while their folders exist;
 * - a failed start (Python not found, numpy missing, a bad resource URI, a GUID that is not the
 *   one of the model description beside the resources) is logged through the host's logger
 *   callback and fmi2Instantiate returns NULL.
 *
 * Build (orchestrator/build.py does it): cc -shared -fPIC -fvisibility=hidden -I<Python.h dir>
 * -I<fmi2 headers> -DLCT_PYTHON_HOME='"<sys.base_prefix>"' fmi2_python.c -L<libdir> -lpython3.X
 * -Wl,-rpath,<libdir> -Wl,-z,nodelete -ldl
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "fmi2Functions.h"

#ifndef LCT_PYTHON_HOME
#define LCT_PYTHON_HOME ""
#endif

/* ------------------------------------------------------------------------------------------------
 * The Python side: loading a slave class from a resources folder, the variable table, tracebacks.
 * Run once per interpreter, as the module _lct_fmi2_host, which every FMU's copy of this library
 * shares (so each knows the resource folders all of them put on sys.path).
 */
static const char BOOTSTRAP[] =
    "import importlib, os, sys, traceback\n"
    "folders = []  # every resources folder put on sys.path, in the order of their first load\n"
    "def _under(f, folders):\n"
    "    return any(f.startswith(d + os.sep) for d in folders)\n"
    "def load(resources):\n"
    "    # a bundled module whose file was deleted with its FMU folder is imported again from here\n"
    "    gone = [d for d in folders if not os.path.isdir(d)]\n"
    "    if gone:\n"
    "        for name, mod in list(sys.modules.items()):\n"
    "            f = getattr(mod, '__file__', None)\n"
    "            if isinstance(f, str) and _under(f, gone) and not os.path.exists(f):\n"
    "                del sys.modules[name]\n"
    "        for d in gone:\n"
    "            folders.remove(d)\n"
    "            while d in sys.path:\n"
    "                sys.path.remove(d)\n"
    "    if resources not in sys.path:\n"
    "        sys.path.insert(0, resources)\n"
    "    if resources not in folders:\n"
    "        folders.append(resources)\n"
    "    importlib.invalidate_caches()\n"
    "    with open(os.path.join(resources, 'slavemodule.txt')) as fh:\n"
    "        modname = fh.readline().strip()\n"
    "    mod = importlib.import_module(modname)\n"
    "    best, depth = None, 0\n"
    "    for obj in vars(mod).values():\n"
    "        if isinstance(obj, type) and obj.__module__ == modname:\n"
    "            names = [k.__name__ for k in obj.__mro__]\n"
    "            if 'Fmi2Slave' in names and names.index('Fmi2Slave') > depth:\n"
    "                best, depth = obj, names.index('Fmi2Slave')\n"
    "    if best is None:\n"
    "        raise ImportError(f'module {modname} defines no Fmi2Slave subclass')\n"
    "    return best\n"
    "_TYPES = {'Real': 1, 'Integer': 2, 'Boolean': 3, 'String': 4}\n"
    "def table(slave):\n"
    "    # per value reference: type (bits 0-2), settable before initialisation ends (bit 3),\n"
    "    # settable after (bit 4); names for the messages\n"
    "    n = max(slave.vars) + 1 if slave.vars else 0\n"
    "    codes, names = bytearray(n), [''] * n\n"
    "    for vr, v in slave.vars.items():\n"
    "        caus = v.causality.name if v.causality is not None else 'local'\n"
    "        var = v.variability.name if v.variability is not None else 'continuous'\n"
    "        ini = v.initial.name if v.initial is not None else ('exact' if caus == 'parameter' else None)\n"
    "        code = 0\n"
    "        for base in type(v).__mro__:\n"
    "            code = _TYPES.get(base.__name__, 0)\n"
    "            if code:\n"
    "                break\n"
    "        if var != 'constant' and (ini in ('exact', 'approx') or caus == 'input'):\n"
    "            code |= 8\n"
    "        if caus == 'input' or (caus == 'parameter' and var == 'tunable'):\n"
    "            code |= 16\n"
    "        codes[vr], names[vr] = code, v.name\n"
    "    return bytes(codes), names\n"
    "def describe(exc):\n"
    "    return ''.join(traceback.format_exception(type(exc), exc, exc.__traceback__)).rstrip()\n";

enum { T_REAL = 1, T_INTEGER = 2, T_BOOLEAN = 3, T_STRING = 4, SET_BEFORE = 8, SET_AFTER = 16 };
static const char *TYPE_NAME[] = {"unknown", "Real", "Integer", "Boolean", "String"};

typedef enum { S_INSTANTIATED, S_INIT, S_STEP, S_TERMINATED, S_ERROR } State;
static const char *STATE_NAME[] = {"instantiated", "initialization mode", "step complete", "terminated",
                                   "error"};
/* state masks of the calls (FMI 2.0, section 4.2.4, the state machine of a co-simulation slave) */
#define M(s) (1u << (s))
#define GET_STATES (M(S_INIT) | M(S_STEP) | M(S_TERMINATED) | M(S_ERROR))
#define SET_STATES (M(S_INSTANTIATED) | M(S_INIT) | M(S_STEP))

static PyObject *g_load, *g_table, *g_describe; /* the bootstrap's functions (this copy's) */
static int g_python_failed;                         /* the interpreter could not be started */
static char g_python_error[1024];

#define MAGIC 0x4c435446u /* "LCTF": a live instance of this library */

typedef struct {
    fmi2ValueReference *vr;
    size_t n, cap;
    PyObject *list; /* the Python list of these references, reused while the host repeats them */
} VrCache;

typedef struct {
    unsigned magic;
    State state;
    char *name, *resources;
    fmi2CallbackFunctions cb;
    int logging_on, visible;
    PyObject *cls, *slave, *queue, *enabled; /* enabled: set of categories, or NULL = all */
    PyObject *m_get[5], *m_set[5];            /* bound get_/set_ methods by type code */
    PyObject *m_do_step;
    unsigned char *codes;
    PyObject *names;
    size_t nvars;
    VrCache get_cache[5], set_cache[5];
    double last_time;
    char error_why[256];
} Inst;

/* ------------------------------------------------------------------------------------------------
 * Logging through the host's callback. The FMI logger's message is a format string: '%' is
 * doubled so that a message is shown as written.
 */
static void emit(const fmi2CallbackFunctions *cb, const char *instance, fmi2Status status, const char *category,
                 const char *text) {
    if (!cb || !cb->logger) return;
    size_t n = strlen(text), extra = 0;
    for (size_t i = 0; i < n; ++i) extra += text[i] == '%';
    char *buf = malloc(n + extra + 1);
    if (!buf) return;
    char *o = buf;
    for (size_t i = 0; i < n; ++i) {
        *o++ = text[i];
        if (text[i] == '%') *o++ = '%';
    }
    *o = 0;
    cb->logger(cb->componentEnvironment, instance ? instance : "", status, category, buf);
    free(buf);
}

static const char *status_category(fmi2Status s) {
    switch (s) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

static void vlogf(Inst *in, fmi2Status status, const char *fmt, va_list ap) {
    char buf[2048];
    vsnprintf(buf, sizeof buf, fmt, ap);
    emit(&in->cb, in->name, status, status_category(status), buf);
}

static fmi2Status fail(Inst *in, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    vlogf(in, fmi2Error, fmt, ap);
    va_end(ap);
    return fmi2Error;
}

/* Pass the slave's queued messages to the host (errors and warnings always; the others when
 * logging is on and their category enabled). Called with the GIL held. */
static void drain(Inst *in) {
    if (!in->queue || !PyList_Check(in->queue) || PyList_GET_SIZE(in->queue) == 0) return;
    Py_ssize_t n = PyList_GET_SIZE(in->queue);
    for (Py_ssize_t i = 0; i < n; ++i) {
        PyObject *m = PyList_GET_ITEM(in->queue, i);
        PyObject *st = PyObject_GetAttrString(m, "status");
        PyObject *cat = PyObject_GetAttrString(m, "category");
        PyObject *msg = PyObject_GetAttrString(m, "msg");
        long status = st ? PyLong_AsLong(st) : fmi2Error;
        if (status == -1 && PyErr_Occurred()) status = fmi2Error;
        PyErr_Clear();
        const char *category = (cat && PyUnicode_Check(cat)) ? PyUnicode_AsUTF8(cat) : NULL;
        PyObject *text = msg ? PyObject_Str(msg) : NULL;
        const char *s = text ? PyUnicode_AsUTF8(text) : NULL;
        PyErr_Clear();
        int show = status >= fmi2Warning ||
                   (in->logging_on && (!in->enabled || (cat && PySet_Contains(in->enabled, cat) == 1)));
        if (show) emit(&in->cb, in->name, (fmi2Status)status, category ? category : status_category(status),
                       s ? s : "(unprintable message)");
        Py_XDECREF(st);
        Py_XDECREF(cat);
        Py_XDECREF(msg);
        Py_XDECREF(text);
    }
    PyList_SetSlice(in->queue, 0, n, NULL);
    PyErr_Clear();
}

/* The pending Python exception as text (its traceback); clears it. Called with the GIL held. */
static void exception_text(char *out, size_t size) {
    PyObject *type, *value, *tb;
    PyErr_Fetch(&type, &value, &tb);
    PyErr_NormalizeException(&type, &value, &tb);
    if (tb && value) PyException_SetTraceback(value, tb);
    const char *s = NULL;
    PyObject *text = NULL;
    if (value && g_describe) text = PyObject_CallOneArg(g_describe, value);
    if (!text && value) {
        PyErr_Clear();
        text = PyObject_Str(value);
    }
    if (text) s = PyUnicode_AsUTF8(text);
    snprintf(out, size, "%s", s ? s : "unknown Python error");
    PyErr_Clear();
    Py_XDECREF(text);
    Py_XDECREF(type);
    Py_XDECREF(value);
    Py_XDECREF(tb);
}

/* A Python exception in a call: log it with its traceback, enter the error state. */
static fmi2Status python_failed(Inst *in, const char *call) {
    char text[4096];
    exception_text(text, sizeof text);
    drain(in);
    in->state = S_ERROR;
    snprintf(in->error_why, sizeof in->error_why, "%s raised a Python exception", call);
    return fail(in, "%s: Python exception (the instance is now in the error state; call fmi2Reset or "
                    "fmi2FreeInstance): %s", call, text);
}

/* ------------------------------------------------------------------------------------------------
 * The interpreter.
 */
static int start_python(void) {
    if (g_python_failed) return 0;
    if (!Py_IsInitialized()) {
        /* A host process may already run another Python: two interpreters in one process crash. */
        void *other = dlsym(RTLD_DEFAULT, "Py_IsInitialized");
        if (other && other != (void *)Py_IsInitialized) {
            int (*other_init)(void) = (int (*)(void))other;
            if (other_init()) {
                snprintf(g_python_error, sizeof g_python_error,
                         "the host process runs another Python interpreter than this FMU's libpython "
                         "(Python %s)", PY_VERSION);
                g_python_failed = 1;
                return 0;
            }
        }
        /* numpy's and scipy's extension modules resolve CPython's symbols globally */
        Dl_info info;
        if (dladdr((void *)Py_IsInitialized, &info) && info.dli_fname)
            dlopen(info.dli_fname, RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD);
        PyConfig config;
        PyConfig_InitPythonConfig(&config);
        config.install_signal_handlers = 0;
        config.parse_argv = 0;
        const char *home = getenv("PYTHONHOME");
        struct stat sb;
        PyStatus st = PyStatus_Ok();
        if ((!home || !*home) && LCT_PYTHON_HOME[0] && stat(LCT_PYTHON_HOME, &sb) == 0)
            st = PyConfig_SetBytesString(&config, &config.home, LCT_PYTHON_HOME);
        if (!PyStatus_Exception(st)) st = Py_InitializeFromConfig(&config);
        PyConfig_Clear(&config);
        if (PyStatus_Exception(st)) {
            snprintf(g_python_error, sizeof g_python_error,
                     "cannot start Python %s (PYTHONHOME=%s; built with the Python at %s): %s%s%s", PY_VERSION,
                     home && *home ? home : "(unset)", LCT_PYTHON_HOME, st.func ? st.func : "",
                     st.func ? ": " : "", st.err_msg ? st.err_msg : "unknown error");
            g_python_failed = 1;
            return 0;
        }
        PyEval_SaveThread(); /* the interpreter stays; every call takes the GIL as it needs it */
    }
    if (!g_load) {
        PyGILState_STATE gil = PyGILState_Ensure();
        PyObject *mod = PyImport_AddModule("_lct_fmi2_host"); /* borrowed; created if absent */
        PyObject *ns = mod ? PyModule_GetDict(mod) : NULL;     /* borrowed */
        PyObject *r = NULL;
        if (ns && PyDict_GetItemString(ns, "load")) r = Py_NewRef(Py_None); /* another FMU ran it */
        else if (ns && PyDict_SetItemString(ns, "__builtins__", PyEval_GetBuiltins()) == 0)
            r = PyRun_String(BOOTSTRAP, Py_file_input, ns, ns);
        if (r) {
            g_load = PyDict_GetItemString(ns, "load");
            g_table = PyDict_GetItemString(ns, "table");
            g_describe = PyDict_GetItemString(ns, "describe");
            Py_XINCREF(g_load);
            Py_XINCREF(g_table);
            Py_XINCREF(g_describe);
        } else {
            char text[900];
            exception_text(text, sizeof text);
            snprintf(g_python_error, sizeof g_python_error, "the FMU loader failed in Python: %s", text);
        }
        Py_XDECREF(r);
        PyGILState_Release(gil);
        if (!g_load) return 0;
    }
    return 1;
}

/* ------------------------------------------------------------------------------------------------
 * Instances.
 */
static void clear_cache(VrCache *c) {
    free(c->vr);
    Py_XDECREF(c->list);
    memset(c, 0, sizeof *c);
}

static void release_slave(Inst *in) {
    for (int t = 0; t < 5; ++t) {
        Py_CLEAR(in->m_get[t]);
        Py_CLEAR(in->m_set[t]);
        clear_cache(&in->get_cache[t]);
        clear_cache(&in->set_cache[t]);
    }
    Py_CLEAR(in->m_do_step);
    Py_CLEAR(in->queue);
    Py_CLEAR(in->slave);
    Py_CLEAR(in->names);
    free(in->codes);
    in->codes = NULL;
    in->nvars = 0;
}

static const char *GET_NAMES[] = {NULL, "get_real", "get_integer", "get_boolean", "get_string"};
static const char *SET_NAMES[] = {NULL, "set_real", "set_integer", "set_boolean", "set_string"};

/* Create the Python slave object and read its variable table (GIL held). 0 and a pending
 * exception on failure. */
static int make_slave(Inst *in) {
    release_slave(in);
    PyObject *args = PyTuple_New(0);
    PyObject *kw = Py_BuildValue("{s:s,s:s,s:O}", "instance_name", in->name, "resources", in->resources, "visible",
                                 in->visible ? Py_True : Py_False);
    in->slave = (args && kw) ? PyObject_Call(in->cls, args, kw) : NULL;
    Py_XDECREF(args);
    Py_XDECREF(kw);
    if (!in->slave) return 0;
    in->queue = PyObject_GetAttrString(in->slave, "log_queue");
    if (!in->queue) return 0;
    PyObject *tab = PyObject_CallOneArg(g_table, in->slave);
    if (!tab) return 0;
    PyObject *codes = PyTuple_GetItem(tab, 0);
    in->names = PyTuple_GetItem(tab, 1);
    Py_XINCREF(in->names);
    if (!codes || !PyBytes_Check(codes) || !in->names) {
        Py_DECREF(tab);
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_TypeError, "bad variable table");
        return 0;
    }
    in->nvars = (size_t)PyBytes_GET_SIZE(codes);
    in->codes = malloc(in->nvars ? in->nvars : 1);
    memcpy(in->codes, PyBytes_AS_STRING(codes), in->nvars);
    Py_DECREF(tab);
    for (int t = 1; t < 5; ++t) {
        in->m_get[t] = PyObject_GetAttrString(in->slave, GET_NAMES[t]);
        in->m_set[t] = PyObject_GetAttrString(in->slave, SET_NAMES[t]);
        if (!in->m_get[t] || !in->m_set[t]) return 0;
    }
    in->m_do_step = PyObject_GetAttrString(in->slave, "do_step");
    return in->m_do_step != NULL;
}

/* "file:" URI of a local folder to a path: file:///p, file://localhost/p, file:/p; %XX decoded. */
static char *uri_to_path(const char *uri) {
    const char *p;
    if (!uri || strncmp(uri, "file:", 5) != 0) return NULL;
    p = uri + 5;
    if (strncmp(p, "///", 3) == 0) p += 2;
    else if (strncmp(p, "//localhost/", 12) == 0) p += 11;
    else if (strncmp(p, "//", 2) == 0) return NULL; /* another host */
    if (*p != '/') return NULL;
    char *out = malloc(strlen(p) + 1), *o = out;
    if (!out) return NULL;
    for (; *p; ++p) {
        if (*p == '%' && p[1] && p[2]) {
            char hex[3] = {p[1], p[2], 0};
            char *end;
            long v = strtol(hex, &end, 16);
            if (*end || v <= 0) {
                free(out);
                return NULL;
            }
            *o++ = (char)v;
            p += 2;
        } else {
            *o++ = *p;
        }
    }
    *o = 0;
    while (o > out + 1 && o[-1] == '/') *--o = 0;
    return out;
}

/* The guid of the model description beside ``resources`` (the FMU's extraction folder), written into
``out``; 0 when there is no readable model description there (nothing to check against). */
static int model_guid(const char *resources, char *out, size_t size) {
    char path[4200];
    snprintf(path, sizeof path, "%s/../modelDescription.xml", resources);
    FILE *f = fopen(path, "rb");
    if (!f) return 0;
    char head[16384];
    size_t n = fread(head, 1, sizeof head - 1, f);
    fclose(f);
    head[n] = 0;
    const char *g = strstr(head, " guid=\"");
    if (!g) return 0;
    g += 7;
    const char *e = strchr(g, '"');
    if (!e || (size_t)(e - g) >= size) return 0;
    memcpy(out, g, (size_t)(e - g));
    out[e - g] = 0;
    return 1;
}

FMI2_Export const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
FMI2_Export const char *fmi2GetVersion(void) { return fmi2Version; }

FMI2_Export fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                                          fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                                          fmi2Boolean visible, fmi2Boolean loggingOn) {
    char msg[8192];
    const char *name = instanceName ? instanceName : "";
#define REFUSE(...)                                                                \
    do {                                                                           \
        snprintf(msg, sizeof msg, __VA_ARGS__);                                    \
        emit(functions, name, fmi2Error, "logStatusError", msg);                   \
        return NULL;                                                               \
    } while (0)
    if (!functions || !functions->logger) return NULL; /* nowhere to say why */
    if (!instanceName || !*instanceName) REFUSE("fmi2Instantiate: instanceName is NULL or empty");
    if (fmuType != fmi2CoSimulation)
        REFUSE("fmi2Instantiate: fmuType %d is not fmi2CoSimulation: this FMU supports co-simulation only",
               (int)fmuType);
    char *path = uri_to_path(fmuResourceLocation);
    if (!path)
        REFUSE("fmi2Instantiate: fmuResourceLocation '%s' is not a file: URI of a local folder (file:///...)",
               fmuResourceLocation ? fmuResourceLocation : "(NULL)");
    struct stat sb;
    snprintf(msg, sizeof msg, "%s/slavemodule.txt", path);
    if (stat(path, &sb) != 0 || !S_ISDIR(sb.st_mode) || stat(msg, &sb) != 0) {
        snprintf(msg, sizeof msg, "fmi2Instantiate: fmuResourceLocation '%s' is not this FMU's resources folder "
                 "(no %s/slavemodule.txt)", fmuResourceLocation, path);
        free(path);
        emit(functions, name, fmi2Error, "logStatusError", msg);
        return NULL;
    }
    char guid[256];
    if (model_guid(path, guid, sizeof guid) && (!fmuGUID || strcmp(guid, fmuGUID) != 0)) {
        snprintf(msg, sizeof msg, "fmi2Instantiate: fmuGUID '%.200s' is not this FMU's guid '%s' (its "
                 "modelDescription.xml)", fmuGUID ? fmuGUID : "(NULL)", guid);
        free(path);
        emit(functions, name, fmi2Error, "logStatusError", msg);
        return NULL;
    }
    if (!start_python()) {
        free(path);
        REFUSE("fmi2Instantiate: %s", g_python_error);
    }
    Inst *in = calloc(1, sizeof *in);
    in->magic = MAGIC;
    in->name = strdup(name);
    in->resources = path;
    in->cb = *functions;
    in->logging_on = loggingOn != fmi2False;
    in->visible = visible != fmi2False;
    in->state = S_INSTANTIATED;
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *where = PyUnicode_FromString(path);
    in->cls = where ? PyObject_CallOneArg(g_load, where) : NULL;
    Py_XDECREF(where);
    int ok = in->cls && make_slave(in);
    if (!ok) {
        char text[4096];
        exception_text(text, sizeof text);
        drain(in);
        PyObject *sys_path = PySys_GetObject("path"); /* borrowed */
        PyObject *sp = sys_path ? PyObject_Repr(sys_path) : NULL;
        const char *sps = sp ? PyUnicode_AsUTF8(sp) : "?";
        const char *home = getenv("PYTHONHOME"), *pp = getenv("PYTHONPATH");
        snprintf(msg, sizeof msg,
                 "fmi2Instantiate: cannot create the Python slave from %.1000s: %.4000s (Python %s; "
                 "PYTHONHOME=%.500s, PYTHONPATH=%.500s; sys.path=%.1500s)", path, text, PY_VERSION,
                 home ? home : "(unset)", pp ? pp : "(unset)", sps ? sps : "?");
        PyErr_Clear();
        Py_XDECREF(sp);
        emit(functions, name, fmi2Error, "logStatusError", msg);
        release_slave(in);
        Py_CLEAR(in->cls);
        PyGILState_Release(gil);
        in->magic = 0;
        free(in->name);
        free(in->resources);
        free(in);
        return NULL;
    }
    drain(in);
    PyGILState_Release(gil);
    return in;
#undef REFUSE
}

/* The instance behind a component, or NULL (nothing can be logged without one). */
static Inst *inst(fmi2Component c) {
    Inst *in = (Inst *)c;
    return (in && in->magic == MAGIC) ? in : NULL;
}

static int allowed(Inst *in, const char *call, unsigned states) {
    if (states & M(in->state)) return 1;
    if (in->state == S_ERROR)
        fail(in, "%s: not allowed in the error state (%s); call fmi2Reset or fmi2FreeInstance", call, in->error_why);
    else
        fail(in, "%s: not allowed in state '%s' (FMI 2.0 co-simulation state machine)", call,
             STATE_NAME[in->state]);
    return 0;
}

#define INSTANCE(call, states)                        \
    Inst *in = inst(c);                               \
    if (!in) return fmi2Error;                        \
    if (!allowed(in, call, states)) return fmi2Error;

FMI2_Export void fmi2FreeInstance(fmi2Component c) {
    Inst *in = inst(c);
    if (!in) return;
    PyGILState_STATE gil = PyGILState_Ensure();
    drain(in);
    release_slave(in);
    Py_CLEAR(in->cls);
    Py_CLEAR(in->enabled);
    PyGILState_Release(gil);
    in->magic = 0;
    free(in->name);
    free(in->resources);
    free(in);
}

FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                                           const fmi2String categories[]) {
    INSTANCE("fmi2SetDebugLogging", ~0u)
    if (nCategories && !categories) return fail(in, "fmi2SetDebugLogging: categories is NULL with nCategories = %zu",
                                                nCategories);
    fmi2Status status = fmi2OK;
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *known = in->slave ? PyObject_GetAttrString(in->slave, "log_categories") : NULL;
    PyObject *set = nCategories ? PySet_New(NULL) : NULL;
    PyErr_Clear();
    for (size_t i = 0; i < nCategories && status == fmi2OK; ++i) {
        PyObject *s = categories[i] ? PyUnicode_FromString(categories[i]) : NULL;
        PyErr_Clear();
        if (!s || !known || PySequence_Contains(known, s) != 1) {
            PyErr_Clear();
            status = fail(in, "fmi2SetDebugLogging: unknown log category '%s' (categories[%zu])",
                          categories[i] ? categories[i] : "(NULL)", i);
        } else {
            PySet_Add(set, s);
        }
        Py_XDECREF(s);
    }
    if (status == fmi2OK) {
        in->logging_on = loggingOn != fmi2False;
        Py_XSETREF(in->enabled, set);
        set = NULL;
    }
    Py_XDECREF(set);
    Py_XDECREF(known);
    PyGILState_Release(gil);
    return status;
}

/* Call a method of the slave with no arguments or with the given tuple; the result (new
 * reference) or NULL after python_failed(). */
static PyObject *call_slave(Inst *in, const char *call, const char *method, PyObject *args) {
    PyObject *m = PyObject_GetAttrString(in->slave, method);
    PyObject *r = m ? (args ? PyObject_Call(m, args, NULL) : PyObject_CallNoArgs(m)) : NULL;
    Py_XDECREF(m);
    if (!r) python_failed(in, call);
    return r;
}

FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                                           fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    INSTANCE("fmi2SetupExperiment", M(S_INSTANTIATED))
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *stop = stopTimeDefined ? PyFloat_FromDouble(stopTime) : Py_NewRef(Py_None);
    PyObject *tol = toleranceDefined ? PyFloat_FromDouble(tolerance) : Py_NewRef(Py_None);
    PyObject *args = Py_BuildValue("(dOO)", startTime, stop, tol);
    PyObject *r = call_slave(in, "fmi2SetupExperiment", "setup_experiment", args);
    Py_XDECREF(args);
    Py_XDECREF(stop);
    Py_XDECREF(tol);
    fmi2Status status = r ? fmi2OK : fmi2Error;
    if (r) in->last_time = startTime;
    Py_XDECREF(r);
    drain(in);
    PyGILState_Release(gil);
    return status;
}

/* A mode change: call the method; False from it is fmi2Error (the slave logged why) and the
 * error state, else move to ``next``. */
static fmi2Status mode_call(fmi2Component c, const char *call, unsigned states, const char *method, State next) {
    INSTANCE(call, states)
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *r = call_slave(in, call, method, NULL);
    fmi2Status status = fmi2Error;
    drain(in); /* the model's own messages first */
    if (r) {
        if (r == Py_False) {
            in->state = S_ERROR;
            snprintf(in->error_why, sizeof in->error_why, "%s failed", call);
            fail(in, "%s: refused by the model (see its message above); the instance is in the error state", call);
        } else {
            in->state = next;
            status = fmi2OK;
        }
        Py_DECREF(r);
    }
    drain(in);
    PyGILState_Release(gil);
    return status;
}

FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    return mode_call(c, "fmi2EnterInitializationMode", M(S_INSTANTIATED), "enter_initialization_mode", S_INIT);
}

FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    return mode_call(c, "fmi2ExitInitializationMode", M(S_INIT), "exit_initialization_mode", S_STEP);
}

FMI2_Export fmi2Status fmi2Terminate(fmi2Component c) {
    return mode_call(c, "fmi2Terminate", M(S_STEP), "terminate", S_TERMINATED);
}

FMI2_Export fmi2Status fmi2Reset(fmi2Component c) {
    INSTANCE("fmi2Reset", ~0u)
    /* pythonfmu's semantics: the slave is created anew from its class (start values included) */
    PyGILState_STATE gil = PyGILState_Ensure();
    drain(in);
    fmi2Status status = fmi2OK;
    if (make_slave(in)) {
        in->state = S_INSTANTIATED;
        in->error_why[0] = 0;
    } else {
        status = python_failed(in, "fmi2Reset");
        release_slave(in);
        /* no slave left: only fmi2FreeInstance (and a new fmi2Reset) can follow */
        snprintf(in->error_why, sizeof in->error_why, "fmi2Reset could not create the slave anew");
    }
    drain(in);
    PyGILState_Release(gil);
    return status;
}

/* ------------------------------------------------------------------------------------------------
 * Values. Every reference is checked against the variable table first.
 */
static fmi2Status check_refs(Inst *in, const char *call, const fmi2ValueReference vr[], size_t nvr,
                             const void *values, int type, int setting) {
    if (nvr && (!vr || !values))
        return fail(in, "%s: %s is NULL with nvr = %zu", call, vr ? "the value array" : "vr", nvr);
    if (!in->slave) return fail(in, "%s: the instance has no model (a failed fmi2Reset)", call);
    int need = setting ? (in->state == S_STEP ? SET_AFTER : SET_BEFORE) : 0;
    for (size_t i = 0; i < nvr; ++i) {
        fmi2ValueReference r = vr[i];
        int code = r < in->nvars ? in->codes[r] : 0;
        if ((code & 7) == 0)
            return fail(in, "%s: vr[%zu] = %u is not a value reference of this FMU (%zu variables)", call, i,
                        (unsigned)r, in->nvars);
        PyObject *nm = PyList_GetItem(in->names, (Py_ssize_t)r); /* borrowed */
        const char *name = nm ? PyUnicode_AsUTF8(nm) : "?";
        if (!name) {
            PyErr_Clear();
            name = "?";
        }
        if ((code & 7) != type)
            return fail(in, "%s: vr[%zu] = %u (%s) is a %s variable, not %s", call, i, (unsigned)r, name,
                        TYPE_NAME[code & 7], TYPE_NAME[type]);
        if (need && !(code & need))
            return fail(in, "%s: vr[%zu] = %u (%s) cannot be set in state '%s' (FMI 2.0: %s)", call, i, (unsigned)r,
                        name, STATE_NAME[in->state],
                        need == SET_AFTER ? "only inputs and tunable parameters after initialisation"
                                          : "only variables with a start value before initialisation ends");
    }
    return fmi2OK;
}

/* The Python list of the references, reused while a host repeats the same request. */
static PyObject *vr_list(VrCache *cache, const fmi2ValueReference vr[], size_t nvr) {
    if (cache->list && cache->n == nvr && memcmp(cache->vr, vr, nvr * sizeof *vr) == 0)
        return Py_NewRef(cache->list);
    PyObject *list = PyList_New((Py_ssize_t)nvr);
    if (!list) return NULL;
    for (size_t i = 0; i < nvr; ++i) {
        PyObject *v = PyLong_FromUnsignedLong(vr[i]);
        if (!v) {
            Py_DECREF(list);
            return NULL;
        }
        PyList_SET_ITEM(list, (Py_ssize_t)i, v);
    }
    if (nvr > cache->cap) {
        fmi2ValueReference *p = realloc(cache->vr, nvr * sizeof *vr);
        if (!p) return list;
        cache->vr = p;
        cache->cap = nvr;
    }
    memcpy(cache->vr, vr, nvr * sizeof *vr);
    cache->n = nvr;
    Py_XSETREF(cache->list, Py_NewRef(list));
    return list;
}

static fmi2Status get_values(fmi2Component c, const char *call, int type, const fmi2ValueReference vr[],
                             size_t nvr, void *values) {
    INSTANCE(call, GET_STATES)
    if (check_refs(in, call, vr, nvr, values, type, 0) != fmi2OK) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    PyGILState_STATE gil = PyGILState_Ensure();
    fmi2Status status = fmi2OK;
    PyObject *list = vr_list(&in->get_cache[type], vr, nvr);
    PyObject *res = list ? PyObject_CallOneArg(in->m_get[type], list) : NULL;
    Py_XDECREF(list);
    if (!res) {
        status = python_failed(in, call);
    } else if (!PyList_Check(res) || PyList_GET_SIZE(res) != (Py_ssize_t)nvr) {
        status = fail(in, "%s: the model returned %zd values for %zu references", call,
                      PyList_Check(res) ? PyList_GET_SIZE(res) : (Py_ssize_t)-1, nvr);
    } else {
        for (size_t i = 0; i < nvr && status == fmi2OK; ++i) {
            PyObject *item = PyList_GET_ITEM(res, (Py_ssize_t)i);
            if (type == T_REAL) {
                double d = PyFloat_AsDouble(item);
                if (d == -1.0 && PyErr_Occurred()) status = python_failed(in, call);
                else ((fmi2Real *)values)[i] = d;
            } else if (type == T_INTEGER) {
                long v = PyLong_AsLong(item);
                if (v == -1 && PyErr_Occurred()) status = python_failed(in, call);
                else ((fmi2Integer *)values)[i] = (fmi2Integer)v;
            } else if (type == T_BOOLEAN) {
                int b = PyObject_IsTrue(item);
                if (b < 0) status = python_failed(in, call);
                else ((fmi2Boolean *)values)[i] = b ? fmi2True : fmi2False;
            } else {
                /* no String variable is ever declared by the project's FMUs: check_refs refused */
                status = fail(in, "%s: String variables are not supported", call);
            }
        }
    }
    Py_XDECREF(res);
    drain(in);
    PyGILState_Release(gil);
    return status;
}

static fmi2Status set_values(fmi2Component c, const char *call, int type, const fmi2ValueReference vr[],
                             size_t nvr, const void *values) {
    INSTANCE(call, SET_STATES)
    if (check_refs(in, call, vr, nvr, values, type, 1) != fmi2OK) return fmi2Error;
    if (nvr == 0) return fmi2OK;
    if (type == T_STRING) return fail(in, "%s: String variables are not supported", call);
    PyGILState_STATE gil = PyGILState_Ensure();
    fmi2Status status = fmi2OK;
    PyObject *list = vr_list(&in->set_cache[type], vr, nvr);
    PyObject *vals = PyList_New((Py_ssize_t)nvr);
    for (size_t i = 0; vals && i < nvr; ++i) {
        PyObject *v = type == T_REAL      ? PyFloat_FromDouble(((const fmi2Real *)values)[i])
                      : type == T_INTEGER ? PyLong_FromLong(((const fmi2Integer *)values)[i])
                                          : PyBool_FromLong(((const fmi2Boolean *)values)[i] != fmi2False);
        PyList_SET_ITEM(vals, (Py_ssize_t)i, v);
    }
    PyObject *res = (list && vals) ? PyObject_CallFunctionObjArgs(in->m_set[type], list, vals, NULL) : NULL;
    if (!res) status = python_failed(in, call);
    Py_XDECREF(res);
    Py_XDECREF(list);
    Py_XDECREF(vals);
    drain(in);
    PyGILState_Release(gil);
    return status;
}

FMI2_Export fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    return get_values(c, "fmi2GetReal", T_REAL, vr, nvr, value);
}
FMI2_Export fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      fmi2Integer value[]) {
    return get_values(c, "fmi2GetInteger", T_INTEGER, vr, nvr, value);
}
FMI2_Export fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      fmi2Boolean value[]) {
    return get_values(c, "fmi2GetBoolean", T_BOOLEAN, vr, nvr, value);
}
FMI2_Export fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                     fmi2String value[]) {
    return get_values(c, "fmi2GetString", T_STRING, vr, nvr, value);
}
FMI2_Export fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                   const fmi2Real value[]) {
    return set_values(c, "fmi2SetReal", T_REAL, vr, nvr, value);
}
FMI2_Export fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Integer value[]) {
    return set_values(c, "fmi2SetInteger", T_INTEGER, vr, nvr, value);
}
FMI2_Export fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                      const fmi2Boolean value[]) {
    return set_values(c, "fmi2SetBoolean", T_BOOLEAN, vr, nvr, value);
}
FMI2_Export fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                     const fmi2String value[]) {
    return set_values(c, "fmi2SetString", T_STRING, vr, nvr, value);
}

/* ------------------------------------------------------------------------------------------------
 * Stepping and status.
 */
FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                                  fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    INSTANCE("fmi2DoStep", M(S_STEP))
    PyGILState_STATE gil = PyGILState_Ensure();
    PyObject *args[2] = {PyFloat_FromDouble(currentCommunicationPoint), PyFloat_FromDouble(communicationStepSize)};
    PyObject *r = (args[0] && args[1]) ? PyObject_Vectorcall(in->m_do_step, args, 2, NULL) : NULL;
    Py_XDECREF(args[0]);
    Py_XDECREF(args[1]);
    fmi2Status status;
    if (!r) {
        status = python_failed(in, "fmi2DoStep");
    } else {
        int ok = PyObject_IsTrue(r);
        Py_DECREF(r);
        if (ok < 0) status = python_failed(in, "fmi2DoStep");
        else if (ok) {
            status = fmi2OK;
            in->last_time = currentCommunicationPoint + communicationStepSize;
        } else {
            status = fmi2Discard; /* refused; the model has logged why and is as before the call */
        }
    }
    if (in->queue && PyList_GET_SIZE(in->queue)) drain(in);
    PyGILState_Release(gil);
    return status;
}

#define STATUS_STATES (M(S_STEP) | M(S_TERMINATED) | M(S_ERROR))

FMI2_Export fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)value;
    INSTANCE("fmi2GetStatus", STATUS_STATES)
    (void)s; /* fmi2DoStepStatus and fmi2PendingStatus exist only for asynchronous steps */
    return fmi2Discard;
}

FMI2_Export fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    INSTANCE("fmi2GetRealStatus", STATUS_STATES)
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    if (!value) return fail(in, "fmi2GetRealStatus: value is NULL");
    *value = in->last_time;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s;
    (void)value;
    INSTANCE("fmi2GetIntegerStatus", STATUS_STATES)
    return fmi2Discard;
}

FMI2_Export fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    INSTANCE("fmi2GetBooleanStatus", STATUS_STATES)
    if (s != fmi2Terminated) return fmi2Discard;
    if (!value) return fail(in, "fmi2GetBooleanStatus: value is NULL");
    *value = fmi2False; /* the model never asks to end the simulation */
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s;
    (void)value;
    INSTANCE("fmi2GetStringStatus", STATUS_STATES)
    return fmi2Discard;
}

/* ------------------------------------------------------------------------------------------------
 * What the model description declares absent: fmi2Error with a log, nothing else.
 */
#define UNSUPPORTED(call, flag)                                                                  \
    Inst *in = inst(c);                                                                          \
    if (!in) return fmi2Error;                                                                   \
    return fail(in, "%s: not supported (the model description declares %s)", call, flag);

FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    (void)FMUstate;
    UNSUPPORTED("fmi2GetFMUstate", "canGetAndSetFMUstate=\"false\"")
}
FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    (void)FMUstate;
    UNSUPPORTED("fmi2SetFMUstate", "canGetAndSetFMUstate=\"false\"")
}
FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    (void)FMUstate;
    UNSUPPORTED("fmi2FreeFMUstate", "canGetAndSetFMUstate=\"false\"")
}
FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    (void)FMUstate;
    (void)size;
    UNSUPPORTED("fmi2SerializedFMUstateSize", "canSerializeFMUstate=\"false\"")
}
FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                             size_t size) {
    (void)FMUstate;
    (void)serializedState;
    (void)size;
    UNSUPPORTED("fmi2SerializeFMUstate", "canSerializeFMUstate=\"false\"")
}
FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                               fmi2FMUstate *FMUstate) {
    (void)FMUstate;
    (void)serializedState;
    (void)size;
    UNSUPPORTED("fmi2DeSerializeFMUstate", "canSerializeFMUstate=\"false\"")
}
FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                                    size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                                    size_t nKnown, const fmi2Real dvKnown[], fmi2Real dvUnknown[]) {
    (void)vUnknown_ref;
    (void)nUnknown;
    (void)vKnown_ref;
    (void)nKnown;
    (void)dvKnown;
    (void)dvUnknown;
    UNSUPPORTED("fmi2GetDirectionalDerivative", "providesDirectionalDerivative=\"false\"")
}
FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                   const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    UNSUPPORTED("fmi2SetRealInputDerivatives", "canInterpolateInputs=\"false\"")
}
FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                    const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    UNSUPPORTED("fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder=\"0\"")
}
FMI2_Export fmi2Status fmi2CancelStep(fmi2Component c) {
    UNSUPPORTED("fmi2CancelStep", "canRunAsynchronuously=\"false\"")
}
