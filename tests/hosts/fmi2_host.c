/*
 * fmi2_host.c - a small generic FMI 2.0 co-simulation host with no Python in the process.
 *
 * It dlopen()s the binary of an UNZIPPED FMU, resolves the fmi2 functions, and runs a
 * co-simulation from command-line arguments, so that a test can check an FMU the way a
 * C/C++ tool (a real-time target, a PLC runtime, OMSimulator) loads it. It has no XML
 * parser on purpose: the caller passes value references (the Python side of the tests,
 * tests/hosts/__init__.py, reads them from modelDescription.xml by name).
 *
 * Command line
 * ------------
 *   fmi2_host FMU_DIR MODEL_IDENTIFIER GUID [options]
 *
 *   FMU_DIR            the unzipped FMU (binary: FMU_DIR/binaries/linux64/MODEL_IDENTIFIER.so,
 *                      resource location: file://FMU_DIR/resources)
 *   MODEL_IDENTIFIER   <CoSimulation modelIdentifier=...>
 *   GUID               <fmiModelDescription guid=...>
 *
 *   --set VR=VALUE     a start value, set after fmi2SetupExperiment and before
 *                      fmi2EnterInitializationMode. Typed by an optional prefix:
 *                        r:VR=1.5 (Real, the default: "--set 7=1.5" is a Real),
 *                        i:VR=3 (Integer), b:VR=1 (Boolean: 1/0/true/false),
 *                        s:VR=text (String, the rest of the argument verbatim).
 *                      Repeatable; applied in the order given.
 *   --input FILE       input CSV: header "time,VR,VR,..." (Real inputs by value reference),
 *                      one row per time, rows in non-decreasing time. Before each
 *                      fmi2DoStep(t, h) every input is set to its value at t, linearly
 *                      interpolated between rows (as FMPy does for continuous Reals) and
 *                      held constant before the first row and after the last.
 *   --output FILE      output CSV: header "time,VR,VR,..." with the VRs of --record, one row
 *                      after initialization and one after every step, values "%.17g"
 *                      (round-trip exact). Written on the first cycle only.
 *   --record VR,VR,..  the Real value references to write (default: none)
 *   --start T          start time [s] (default 0)
 *   --stop T           stop time [s] (default 1)
 *   --step H           communication step [s] (default 1e-3); the last step is shortened
 *                      to land on --stop exactly
 *   --cycles N         run N full cycles (instantiate, setup, start values, init, steps,
 *                      terminate, free) in this process (default 1). Each cycle's recorded
 *                      trajectory must equal the first cycle's bit for bit, else exit 5.
 *   --replay T         once per cycle, at the first communication point >= T: fmi2GetFMUstate,
 *                      fmi2SerializeFMUstate, run to --stop, fmi2DeSerializeFMUstate, fmi2SetFMUstate,
 *                      run from T to --stop again; the replayed trajectory must equal the first
 *                      run's bit for bit (else exit 5). Output rows are those of the first run.
 *   --fail-first VR=VALUE
 *                      before the cycles, one instance with the start values and then this one
 *                      (typed like --set; repeatable) that the FMU must refuse: a call up to
 *                      fmi2ExitInitializationMode returns fmi2Discard or fmi2Error (printed on
 *                      stderr like any failed call), the instance is freed, and the cycles run in
 *                      the same process. Exit 5 when every call succeeds, 2 after fmi2Fatal. One
 *                      process then checks an error path and the normal one, e.g. under valgrind,
 *                      whose start-up of the FMU's interpreter is most of such a run's time.
 *   --debug-logging    instantiate with loggingOn = fmi2True (default fmi2False)
 *   --quiet            do not print the summary line on stdout
 *
 * The logger prints every FMU message to stderr as "[status] category: message".
 *
 * Exit status
 * -----------
 *   0  every call returned fmi2OK or fmi2Warning
 *   1  bad command line
 *   2  an FMI call returned fmi2Discard, fmi2Error or fmi2Fatal (the call, the time and the
 *      status are printed on stderr; after fmi2Error the instance is freed, after fmi2Fatal
 *      nothing more is called, as the FMI 2.0 state machine requires)
 *   3  the binary or a function could not be loaded
 *   4  a CSV could not be read or written
 *   5  a cycle or a replay did not reproduce the first trajectory bit for bit
 *
 * Build: gcc -std=c99 -Wall -Wextra -Werror -O2 fmi2_host.c -o fmi2_host -ldl
 *
 * One file of about 600 lines on purpose: a test (or a user) compiles it with one command and
 * nothing else, like the Reference FMUs' fmusim; it is a program, not a library.
 */
#define _POSIX_C_SOURCE 200809L
#include <dlfcn.h>
#include <errno.h>
#include <limits.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ---- the FMI 2.0 types this host needs (fmi2TypesPlatform.h / fmi2FunctionTypes.h) ---- */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef void *fmi2FMUstate;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef char fmi2Char;
typedef const fmi2Char *fmi2String;
typedef char fmi2Byte;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;
typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String,
                                   fmi2String, ...);
typedef struct {
    fmi2CallbackLogger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(fmi2ComponentEnvironment, fmi2Status);
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

typedef struct {
    fmi2Component (*instantiate)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                 const fmi2CallbackFunctions *, fmi2Boolean, fmi2Boolean);
    void (*freeInstance)(fmi2Component);
    fmi2Status (*setupExperiment)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real, fmi2Boolean,
                                  fmi2Real);
    fmi2Status (*enterInitializationMode)(fmi2Component);
    fmi2Status (*exitInitializationMode)(fmi2Component);
    fmi2Status (*terminate)(fmi2Component);
    fmi2Status (*setReal)(fmi2Component, const fmi2ValueReference *, size_t, const fmi2Real *);
    fmi2Status (*setInteger)(fmi2Component, const fmi2ValueReference *, size_t,
                             const fmi2Integer *);
    fmi2Status (*setBoolean)(fmi2Component, const fmi2ValueReference *, size_t,
                             const fmi2Boolean *);
    fmi2Status (*setString)(fmi2Component, const fmi2ValueReference *, size_t, const fmi2String *);
    fmi2Status (*getReal)(fmi2Component, const fmi2ValueReference *, size_t, fmi2Real *);
    fmi2Status (*doStep)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);
    /* optional (only with --replay) */
    fmi2Status (*getFMUstate)(fmi2Component, fmi2FMUstate *);
    fmi2Status (*setFMUstate)(fmi2Component, fmi2FMUstate);
    fmi2Status (*freeFMUstate)(fmi2Component, fmi2FMUstate *);
    fmi2Status (*serializedFMUstateSize)(fmi2Component, fmi2FMUstate, size_t *);
    fmi2Status (*serializeFMUstate)(fmi2Component, fmi2FMUstate, fmi2Byte *, size_t);
    fmi2Status (*deSerializeFMUstate)(fmi2Component, const fmi2Byte *, size_t, fmi2FMUstate *);
} Fmi2Api;

enum { EXIT_USAGE = 1, EXIT_FMU_STATUS = 2, EXIT_LOAD = 3, EXIT_IO = 4, EXIT_MISMATCH = 5 };

typedef struct {
    char type; /* 'r', 'i', 'b', 's' */
    fmi2ValueReference vr;
    fmi2Real real;
    fmi2Integer integer;
    fmi2Boolean boolean;
    const char *string;
} StartValue;

typedef struct {
    size_t rows, cols;         /* cols = number of input VRs (time excluded) */
    fmi2ValueReference *vrs;
    double *time;              /* rows */
    double *values;            /* rows x cols, row-major */
    size_t cursor;             /* first row after the last time asked for: O(1) per step */
} InputTable;

typedef struct {
    const char *fmu_dir, *model_identifier, *guid, *input_path, *output_path;
    StartValue *starts, *failing;
    size_t n_starts, n_failing;
    fmi2ValueReference *record;
    size_t n_record;
    double start, stop, step, replay_at;
    long cycles;
    int replay, debug_logging, quiet;
} Options;

/* A failed call: which function, at which time, with which status (set by check()). */
static const char *const STATUS_NAMES[] = {"fmi2OK",    "fmi2Warning", "fmi2Discard",
                                           "fmi2Error", "fmi2Fatal",   "fmi2Pending"};

static const char *status_name(fmi2Status s) {
    return (s >= fmi2OK && s <= fmi2Pending) ? STATUS_NAMES[s] : "unknown status";
}

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    (void)env;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s] %s %s: ", status_name(status), instance ? instance : "?",
            category ? category : "");
    if (message) vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

static void die(int code, const char *fmt, ...) {
    va_list args;
    va_start(args, fmt);
    fputs("fmi2_host: ", stderr);
    vfprintf(stderr, fmt, args);
    fputc('\n', stderr);
    va_end(args);
    exit(code);
}

/* ---- command line ---- */

static double parse_double(const char *text, const char *what) {
    char *end;
    errno = 0;
    double v = strtod(text, &end);
    if (end == text || *end != '\0' || errno == ERANGE) die(EXIT_USAGE, "%s: not a number: '%s'", what, text);
    return v;
}

static long parse_long(const char *text, const char *what) {
    char *end;
    errno = 0;
    long v = strtol(text, &end, 10);
    if (end == text || *end != '\0' || errno == ERANGE) die(EXIT_USAGE, "%s: not an integer: '%s'", what, text);
    return v;
}

static fmi2ValueReference parse_vr(const char *text, const char *what) {
    long v = parse_long(text, what);
    if (v < 0 || (unsigned long)v > UINT_MAX) die(EXIT_USAGE, "%s: value reference out of range: '%s'", what, text);
    return (fmi2ValueReference)v;
}

static StartValue parse_start(const char *arg) {
    StartValue sv = {'r', 0, 0.0, 0, 0, NULL};
    const char *p = arg;
    if (p[0] && p[1] == ':') {
        sv.type = p[0];
        p += 2;
        if (!strchr("ribs", sv.type)) die(EXIT_USAGE, "--set %s: type prefix must be r:, i:, b: or s:", arg);
    }
    const char *eq = strchr(p, '=');
    if (!eq) die(EXIT_USAGE, "--set %s: expected VR=VALUE", arg);
    char vr_text[32];
    size_t n = (size_t)(eq - p);
    if (n == 0 || n >= sizeof vr_text) die(EXIT_USAGE, "--set %s: bad value reference", arg);
    memcpy(vr_text, p, n);
    vr_text[n] = '\0';
    sv.vr = parse_vr(vr_text, "--set");
    const char *value = eq + 1;
    switch (sv.type) {
    case 'r': sv.real = parse_double(value, "--set"); break;
    case 'i': {
        long v = parse_long(value, "--set");
        if (v < INT_MIN || v > INT_MAX) die(EXIT_USAGE, "--set %s: Integer out of range", arg);
        sv.integer = (fmi2Integer)v;
        break;
    }
    case 'b':
        if (!strcmp(value, "1") || !strcmp(value, "true")) sv.boolean = 1;
        else if (!strcmp(value, "0") || !strcmp(value, "false")) sv.boolean = 0;
        else die(EXIT_USAGE, "--set %s: Boolean must be 1, 0, true or false", arg);
        break;
    default: sv.string = value; break;
    }
    return sv;
}

static size_t parse_vr_list(const char *text, fmi2ValueReference **out) {
    size_t n = 1;
    for (const char *c = text; *c; ++c) n += (*c == ',');
    *out = malloc(n * sizeof **out);
    char *copy = strdup(text), *save = NULL;
    size_t k = 0;
    for (char *tok = strtok_r(copy, ",", &save); tok; tok = strtok_r(NULL, ",", &save))
        (*out)[k++] = parse_vr(tok, "--record");
    free(copy);
    return k;
}

static Options parse_options(int argc, char **argv) {
    Options o;
    memset(&o, 0, sizeof o);
    o.stop = 1.0;
    o.step = 1e-3;
    o.cycles = 1;
    if (argc < 4) die(EXIT_USAGE, "usage: fmi2_host FMU_DIR MODEL_IDENTIFIER GUID [options] (see the header of fmi2_host.c)");
    o.fmu_dir = argv[1];
    o.model_identifier = argv[2];
    o.guid = argv[3];
    o.starts = calloc((size_t)argc, sizeof *o.starts);
    o.failing = calloc((size_t)argc, sizeof *o.failing);
    for (int i = 4; i < argc; ++i) {
        const char *a = argv[i];
        int has_value = i + 1 < argc;
#define VALUE() (has_value ? argv[++i] : (die(EXIT_USAGE, "%s needs a value", a), (char *)NULL))
        if (!strcmp(a, "--set")) o.starts[o.n_starts++] = parse_start(VALUE());
        else if (!strcmp(a, "--input")) o.input_path = VALUE();
        else if (!strcmp(a, "--output")) o.output_path = VALUE();
        else if (!strcmp(a, "--record")) o.n_record = parse_vr_list(VALUE(), &o.record);
        else if (!strcmp(a, "--start")) o.start = parse_double(VALUE(), a);
        else if (!strcmp(a, "--stop")) o.stop = parse_double(VALUE(), a);
        else if (!strcmp(a, "--step")) o.step = parse_double(VALUE(), a);
        else if (!strcmp(a, "--cycles")) o.cycles = parse_long(VALUE(), a);
        else if (!strcmp(a, "--replay")) { o.replay = 1; o.replay_at = parse_double(VALUE(), a); }
        else if (!strcmp(a, "--fail-first")) o.failing[o.n_failing++] = parse_start(VALUE());
        else if (!strcmp(a, "--debug-logging")) o.debug_logging = 1;
        else if (!strcmp(a, "--quiet")) o.quiet = 1;
        else die(EXIT_USAGE, "unknown option '%s'", a);
#undef VALUE
    }
    if (!(o.step > 0.0)) die(EXIT_USAGE, "--step must be > 0, got %g", o.step);
    if (!(o.stop >= o.start)) die(EXIT_USAGE, "--stop (%g) must be >= --start (%g)", o.stop, o.start);
    if (o.cycles < 1) die(EXIT_USAGE, "--cycles must be >= 1, got %ld", o.cycles);
    return o;
}

/* ---- input CSV ---- */

static InputTable read_inputs(const char *path) {
    InputTable t = {0, 0, NULL, NULL, NULL, 0};
    if (!path) return t;
    FILE *f = fopen(path, "r");
    if (!f) die(EXIT_IO, "cannot open input '%s': %s", path, strerror(errno));
    char *line = NULL;
    size_t cap = 0;
    if (getline(&line, &cap, f) < 0) die(EXIT_IO, "input '%s' is empty", path);
    line[strcspn(line, "\r\n")] = '\0';
    size_t max_cols = 1;
    for (const char *c = line; *c; ++c) max_cols += (*c == ',');
    char *save = NULL, *tok = strtok_r(line, ",", &save);
    if (!tok || strcmp(tok, "time") != 0) die(EXIT_IO, "input '%s': the first column must be 'time'", path);
    t.vrs = malloc(max_cols * sizeof *t.vrs);
    while ((tok = strtok_r(NULL, ",", &save))) t.vrs[t.cols++] = parse_vr(tok, "input header");
    size_t cap_rows = 1024;
    t.time = malloc(cap_rows * sizeof *t.time);
    t.values = malloc(cap_rows * (t.cols ? t.cols : 1) * sizeof *t.values);
    for (size_t lineno = 2; getline(&line, &cap, f) >= 0; ++lineno) {
        if (line[strspn(line, " \r\n")] == '\0') continue;
        if (t.rows == cap_rows) {
            cap_rows *= 2;
            t.time = realloc(t.time, cap_rows * sizeof *t.time);
            t.values = realloc(t.values, cap_rows * (t.cols ? t.cols : 1) * sizeof *t.values);
        }
        char *p = line, *end;
        for (size_t c = 0; c <= t.cols; ++c) {
            double v = strtod(p, &end); /* "nan" and "inf" are accepted on purpose: bad-input tests */
            if (end == p) die(EXIT_IO, "input '%s' line %zu column %zu: not a number", path, lineno, c + 1);
            if (c == 0) t.time[t.rows] = v;
            else t.values[t.rows * t.cols + c - 1] = v;
            p = end;
            if (c < t.cols) {
                if (*p != ',') die(EXIT_IO, "input '%s' line %zu: expected %zu columns", path, lineno, t.cols + 1);
                ++p;
            }
        }
        if (t.rows > 0 && t.time[t.rows] < t.time[t.rows - 1])
            die(EXIT_IO, "input '%s' line %zu: time goes backwards", path, lineno);
        ++t.rows;
    }
    free(line);
    fclose(f);
    if (t.rows == 0 && t.cols > 0) die(EXIT_IO, "input '%s' has no rows", path);
    return t;
}

/* Input values at time t: linear interpolation, held outside the table (FMPy's convention). */
static void inputs_at(InputTable *t, double time, double *out) {
    size_t hi = t->cursor;
    if (hi > 0 && t->time[hi - 1] > time) hi = 0;      /* time went back (a new cycle): rescan */
    while (hi < t->rows && t->time[hi] <= time) ++hi; /* first row strictly after t */
    t->cursor = hi;
    for (size_t c = 0; c < t->cols; ++c) {
        if (hi == 0) out[c] = t->values[c];
        else if (hi == t->rows) out[c] = t->values[(t->rows - 1) * t->cols + c];
        else {
            size_t lo = hi - 1;
            double t0 = t->time[lo], t1 = t->time[hi];
            double y0 = t->values[lo * t->cols + c], y1 = t->values[hi * t->cols + c];
            out[c] = (time == t0) ? y0 : y0 + (y1 - y0) * (time - t0) / (t1 - t0);
        }
    }
}

/* ---- loading ---- */

static void *need(void *lib, const char *name) {
    void *f = dlsym(lib, name);
    if (!f) die(EXIT_LOAD, "the binary has no symbol %s: %s", name, dlerror());
    return f;
}

static void *load(const Options *o, Fmi2Api *api) {
    char path[4096];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", o->fmu_dir, o->model_identifier);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) die(EXIT_LOAD, "dlopen failed: %s", dlerror());
    /* casts through void* as POSIX dlsym requires; -Wpedantic would object, the standard allows it */
    *(void **)&api->instantiate = need(lib, "fmi2Instantiate");
    *(void **)&api->freeInstance = need(lib, "fmi2FreeInstance");
    *(void **)&api->setupExperiment = need(lib, "fmi2SetupExperiment");
    *(void **)&api->enterInitializationMode = need(lib, "fmi2EnterInitializationMode");
    *(void **)&api->exitInitializationMode = need(lib, "fmi2ExitInitializationMode");
    *(void **)&api->terminate = need(lib, "fmi2Terminate");
    *(void **)&api->setReal = need(lib, "fmi2SetReal");
    *(void **)&api->setInteger = need(lib, "fmi2SetInteger");
    *(void **)&api->setBoolean = need(lib, "fmi2SetBoolean");
    *(void **)&api->setString = need(lib, "fmi2SetString");
    *(void **)&api->getReal = need(lib, "fmi2GetReal");
    *(void **)&api->doStep = need(lib, "fmi2DoStep");
    if (o->replay) {
        *(void **)&api->getFMUstate = need(lib, "fmi2GetFMUstate");
        *(void **)&api->setFMUstate = need(lib, "fmi2SetFMUstate");
        *(void **)&api->freeFMUstate = need(lib, "fmi2FreeFMUstate");
        *(void **)&api->serializedFMUstateSize = need(lib, "fmi2SerializedFMUstateSize");
        *(void **)&api->serializeFMUstate = need(lib, "fmi2SerializeFMUstate");
        *(void **)&api->deSerializeFMUstate = need(lib, "fmi2DeSerializeFMUstate");
    }
    return lib;
}

/* ---- one cycle ---- */

typedef struct {
    const Fmi2Api *api;
    fmi2Component c;
    double time;     /* time of the call being checked, for the message */
} Run;

/* Stop on fmi2Discard and worse: free the instance unless the FMU said fmi2Fatal. */
static void check(Run *run, fmi2Status s, const char *call) {
    if (s == fmi2OK || s == fmi2Warning) return;
    fprintf(stderr, "fmi2_host: %s returned %s at t = %.17g\n", call, status_name(s), run->time);
    if (s != fmi2Fatal && run->c) run->api->freeInstance(run->c);
    exit(EXIT_FMU_STATUS);
}

static fmi2Status set_start(Run *run, const StartValue *sv, const char **call) {
    switch (sv->type) {
    case 'r': *call = "fmi2SetReal (start value)"; return run->api->setReal(run->c, &sv->vr, 1, &sv->real);
    case 'i': *call = "fmi2SetInteger (start value)"; return run->api->setInteger(run->c, &sv->vr, 1, &sv->integer);
    case 'b': *call = "fmi2SetBoolean (start value)"; return run->api->setBoolean(run->c, &sv->vr, 1, &sv->boolean);
    default: *call = "fmi2SetString (start value)"; return run->api->setString(run->c, &sv->vr, 1, &sv->string);
    }
}

static void set_starts(Run *run, const Options *o) {
    const char *call;
    for (size_t k = 0; k < o->n_starts; ++k) {
        fmi2Status s = set_start(run, &o->starts[k], &call);
        check(run, s, call);
    }
}

/* Communication points from `from_step` to the end; rows[k] gets the recorded values after step k. */
static size_t n_steps(const Options *o) {
    double n = (o->stop - o->start) / o->step;
    size_t k = (size_t)n;
    return (n - (double)k > 1e-9) ? k + 1 : k;
}

static double time_of(const Options *o, size_t k) {
    double t = o->start + (double)k * o->step;
    return t > o->stop ? o->stop : t;
}

static void record_row(Run *run, const Options *o, double *row) {
    if (o->n_record) check(run, run->api->getReal(run->c, o->record, o->n_record, row), "fmi2GetReal");
}

static void step_range(Run *run, const Options *o, InputTable *in, double *u, size_t from,
                       size_t to, double *rows) {
    for (size_t k = from; k < to; ++k) {
        double t = time_of(o, k), h = time_of(o, k + 1) - t;
        run->time = t;
        if (in->cols) {
            inputs_at(in, t, u);
            check(run, run->api->setReal(run->c, in->vrs, in->cols, u), "fmi2SetReal (input)");
        }
        check(run, run->api->doStep(run->c, t, h, 1), "fmi2DoStep");
        run->time = t + h;
        record_row(run, o, rows + (k + 1) * o->n_record);
    }
}

static int same_bits(const double *a, const double *b, size_t n) {
    return memcmp(a, b, n * sizeof *a) == 0;
}

static void replay(Run *run, const Options *o, InputTable *in, double *u, double *rows, size_t steps) {
    size_t from = 0;
    while (from < steps && time_of(o, from) < o->replay_at) ++from;
    step_range(run, o, in, u, 0, from, rows);
    fmi2FMUstate state = NULL, restored = NULL;
    size_t size = 0;
    check(run, run->api->getFMUstate(run->c, &state), "fmi2GetFMUstate");
    check(run, run->api->serializedFMUstateSize(run->c, state, &size), "fmi2SerializedFMUstateSize");
    fmi2Byte *bytes = malloc(size ? size : 1);
    check(run, run->api->serializeFMUstate(run->c, state, bytes, size), "fmi2SerializeFMUstate");
    check(run, run->api->freeFMUstate(run->c, &state), "fmi2FreeFMUstate");
    step_range(run, o, in, u, from, steps, rows);
    size_t width = o->n_record, tail = (steps - from) * width;
    double *first = malloc((tail ? tail : 1) * sizeof *first);
    memcpy(first, rows + (from + 1) * width, tail * sizeof *first);
    check(run, run->api->deSerializeFMUstate(run->c, bytes, size, &restored), "fmi2DeSerializeFMUstate");
    check(run, run->api->setFMUstate(run->c, restored), "fmi2SetFMUstate");
    check(run, run->api->freeFMUstate(run->c, &restored), "fmi2FreeFMUstate");
    free(bytes);
    step_range(run, o, in, u, from, steps, rows);
    int same = same_bits(first, rows + (from + 1) * width, tail);
    free(first);
    if (!same) {
        run->api->freeInstance(run->c);
        die(EXIT_MISMATCH, "the replay from t = %g did not reproduce the first run bit for bit", time_of(o, from));
    }
}

/* One instance of the FMU in o->fmu_dir; the host exits when the FMU refuses to instantiate. */
static Run instantiate_run(const Fmi2Api *api, const Options *o) {
    char location[4200];
    snprintf(location, sizeof location, "file://%s/resources", o->fmu_dir);
    /* static: the FMU keeps the pointer to the callbacks for the instance's lifetime */
    static fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    Run run = {api, NULL, o->start};
    run.c = api->instantiate(o->model_identifier, fmi2CoSimulation, o->guid, location, &callbacks,
                             0, o->debug_logging);
    if (!run.c) die(EXIT_FMU_STATUS, "fmi2Instantiate returned NULL (see the FMU's messages above)");
    return run;
}

static void cycle(const Fmi2Api *api, const Options *o, InputTable *in, double *u,
                  double *rows, size_t steps) {
    Run run = instantiate_run(api, o);
    check(&run, api->setupExperiment(run.c, 0, 0.0, o->start, 1, o->stop), "fmi2SetupExperiment");
    set_starts(&run, o);
    check(&run, api->enterInitializationMode(run.c), "fmi2EnterInitializationMode");
    if (in->cols) { /* inputs at the start time are part of the initial state */
        inputs_at(in, o->start, u);
        check(&run, api->setReal(run.c, in->vrs, in->cols, u), "fmi2SetReal (input)");
    }
    check(&run, api->exitInitializationMode(run.c), "fmi2ExitInitializationMode");
    record_row(&run, o, rows);
    if (o->replay) replay(&run, o, in, u, rows, steps);
    else step_range(&run, o, in, u, 0, steps, rows);
    run.time = o->stop;
    check(&run, api->terminate(run.c), "fmi2Terminate");
    api->freeInstance(run.c);
}

/* --fail-first: an instance the FMU must refuse by fmi2ExitInitializationMode; freed, and the host goes on. */
static void failing_instance(const Fmi2Api *api, const Options *o) {
    Run run = instantiate_run(api, o);
    const char *call = "fmi2SetupExperiment";
    fmi2Status s = api->setupExperiment(run.c, 0, 0.0, o->start, 1, o->stop);
    for (size_t k = 0; s <= fmi2Warning && k < o->n_starts + o->n_failing; ++k)
        s = set_start(&run, k < o->n_starts ? &o->starts[k] : &o->failing[k - o->n_starts], &call);
    if (s <= fmi2Warning) { call = "fmi2EnterInitializationMode"; s = api->enterInitializationMode(run.c); }
    if (s <= fmi2Warning) { call = "fmi2ExitInitializationMode"; s = api->exitInitializationMode(run.c); }
    if (s <= fmi2Warning) {
        api->freeInstance(run.c);
        die(EXIT_MISMATCH, "the --fail-first instance initialized without an error");
    }
    fprintf(stderr, "fmi2_host: %s returned %s at t = %.17g (--fail-first)\n", call, status_name(s), run.time);
    if (s == fmi2Fatal) exit(EXIT_FMU_STATUS);   /* nothing more may be called */
    api->freeInstance(run.c);
}

static void write_output(const Options *o, const double *rows, size_t steps) {
    FILE *f = fopen(o->output_path, "w");
    if (!f) die(EXIT_IO, "cannot write output '%s': %s", o->output_path, strerror(errno));
    fputs("time", f);
    for (size_t j = 0; j < o->n_record; ++j) fprintf(f, ",%u", o->record[j]);
    fputc('\n', f);
    for (size_t k = 0; k <= steps; ++k) {
        fprintf(f, "%.17g", time_of(o, k));
        for (size_t j = 0; j < o->n_record; ++j) fprintf(f, ",%.17g", rows[k * o->n_record + j]);
        fputc('\n', f);
    }
    if (fclose(f) != 0) die(EXIT_IO, "cannot write output '%s'", o->output_path);
}

int main(int argc, char **argv) {
    Options o = parse_options(argc, argv);
    InputTable in = read_inputs(o.input_path);
    Fmi2Api api;
    memset(&api, 0, sizeof api);
    void *lib = load(&o, &api);
    size_t steps = n_steps(&o), cells = (steps + 1) * o.n_record;
    double *rows = calloc(cells ? cells : 1, sizeof *rows);
    double *first = calloc(cells ? cells : 1, sizeof *first);
    double *u = calloc(in.cols ? in.cols : 1, sizeof *u);
    if (o.n_failing) failing_instance(&api, &o);
    for (long n = 0; n < o.cycles; ++n) {
        cycle(&api, &o, &in, u, rows, steps);
        if (n == 0) {
            memcpy(first, rows, cells * sizeof *rows);
            if (o.output_path) write_output(&o, rows, steps);
        } else if (!same_bits(first, rows, cells)) {
            die(EXIT_MISMATCH, "cycle %ld did not reproduce cycle 1 bit for bit", n + 1);
        }
    }
    if (!o.quiet)
        printf("fmi2_host: %ld cycle(s) of %zu steps, %zu value(s) recorded per step: OK\n", o.cycles,
               steps, o.n_record);
    free(u);
    free(first);
    free(rows);
    free(in.vrs);
    free(in.time);
    free(in.values);
    free(o.starts);
    free(o.failing);
    free(o.record);
    dlclose(lib);
    return 0;
}
