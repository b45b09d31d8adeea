/*
 * fuzz_fmi_calls.c - libFuzzer harness: the fuzz input is a sequence of FMI 2.0 calls.
 *
 * The FMU's C sources are compiled into the fuzzer (benchmarks/fuzz/run_fuzz.py reads them from
 * <SourceFiles> of the modelDescription), so AddressSanitizer and UndefinedBehaviorSanitizer see
 * every access the FMU makes. Each input is decoded byte by byte into calls on up to two live
 * instances: instantiate (right or wrong GUID, right or wrong interface type), setup, enter/exit
 * initialization, set/get Real/Integer/Boolean/String with arbitrary value references (biased
 * towards the FMU's range) and values (NaN, +-inf, +-0, huge, tiny, denormal, raw bits), doStep
 * with arbitrary current times and step sizes (and runs of up to 256 contiguous 1 ms steps, to
 * reach the motion), get/set/free/serialize/deserialize of FMU states
 * (the serialized bytes flipped, truncated or extended at random), reset, terminate, free,
 * debug logging, status queries. Calls may come in any order: refusing an out-of-order call is
 * the FMU's job, and the harness checks that every returned status is a valid fmi2Status.
 *
 * What the harness itself respects (a host that breaks these is wrong, not the FMU): no NULL
 * component or array pointers; an FMU state is only used with the instance that made it and is
 * freed before that instance; nothing is called on an instance after it returned fmi2Fatal,
 * except fmi2FreeInstance at the end (so leaks are still seen).
 *
 * The logger formats every message with vsnprintf: an FMU that passes a user's string as the
 * format (e.g. a String value "%s%n") crashes here.
 *
 * Build flags: -DFUZZ_GUID="\"{...}\"" (the modelDescription guid), -DFUZZ_N_VR=N (value
 * references 0..N-1 are the FMU's; the harness also sends N..N+3 and raw 32-bit ones),
 * -DFUZZ_RESOURCES="\"file:///...\"" (the resource location an instance gets: a Python FMU's
 * model lives there; without it a folder that does not exist, which the DRC FMU never reads).
 */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#ifndef FUZZ_GUID
#error "compile with -DFUZZ_GUID=\"\\\"{guid}\\\"\""
#endif
#ifndef FUZZ_N_VR
#define FUZZ_N_VR 64
#endif
#ifndef FUZZ_MODEL_IDENTIFIER
#define FUZZ_MODEL_IDENTIFIER "fuzz"
#endif

#ifndef FUZZ_RESOURCES
#define FUZZ_RESOURCES "file:///nonexistent/resources"
#endif

#define N_SLOTS 2
#define N_STATES 2
#define MAX_VALUES 8
#define MAX_CALLS 256

typedef struct {
    const uint8_t *p, *end;
} Reader;

static int more(const Reader *r) { return r->p < r->end; }

static uint8_t u8(Reader *r) { return more(r) ? *r->p++ : 0; }

static uint32_t u32(Reader *r) {
    uint32_t v = 0;
    for (int i = 0; i < 4; ++i) v = (v << 8) | u8(r);
    return v;
}

static double raw_double(Reader *r) {
    uint64_t bits = 0;
    for (int i = 0; i < 8; ++i) bits = (bits << 8) | u8(r);
    double d;
    memcpy(&d, &bits, sizeof d);
    return d;
}

/* Values a controller input or a parameter can meet, weighted towards the awkward ones. */
static double real_value(Reader *r) {
    static const double special[] = {0.0, -0.0, 1.0, -1.0, 1e-3, 2.5e-4, 0.5, 0.7, 0.15, 1e-4,
                                     100.0, 1e6, 1e300, -1e300, 5e-324, 1e-310, 2.0, 1e-9};
    uint8_t k = u8(r);
    if (k < 24) return NAN;
    if (k < 36) return (k & 1) ? INFINITY : -INFINITY;
    if (k < 120) return special[k % (sizeof special / sizeof *special)];
    if (k < 200) return (double)(int8_t)u8(r) * 1e-3 * (1 + u8(r)); /* moderate */
    return raw_double(r);
}

static fmi2ValueReference value_reference(Reader *r) {
    uint8_t k = u8(r);
    if (k < 230) return (fmi2ValueReference)(k % (FUZZ_N_VR + 4));
    return (fmi2ValueReference)u32(r);
}

static const char *string_value(Reader *r, char *scratch, size_t size) {
    static const char *const table[] = {"trapezoidal", "cycloidal", "poly345", "harmonic",
                                        "", "trapezoidal ", "TRAPEZOIDAL", "%s%s%s%n", "%d%x%p",
                                        "trapez", "\xff\xfe", "cycloidal\n", "nonlinear", "linear",
                                        "Linear", "nonlinear\n"};
    uint8_t k = u8(r);
    if (k < 200) return table[k % (sizeof table / sizeof *table)];
    size_t n = u8(r) % (size - 1); /* bytes from the input, NUL-terminated */
    for (size_t i = 0; i < n; ++i) scratch[i] = (char)u8(r);
    scratch[n] = '\0';
    return scratch;
}

/* ---- callbacks ---- */

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...) {
    char buffer[2048];
    va_list args;
    (void)env; (void)status;
    va_start(args, message);
    static int verbatim = -1; /* FUZZ_LOG_VERBATIM=1: a known format-string finding is masked */
    if (verbatim < 0) verbatim = getenv("FUZZ_LOG_VERBATIM") != NULL;
    if (message && verbatim) snprintf(buffer, sizeof buffer, "%s", message);
    else if (message) vsnprintf(buffer, sizeof buffer, message, args);
    va_end(args);
    if (instance) (void)strlen(instance);
    if (category) (void)strlen(category);
    if (getenv("FUZZ_PRINT_LOG")) fprintf(stderr, "[%d] %s\n", (int)status, buffer);
}

static const fmi2CallbackFunctions CALLBACKS = {logger, calloc, free, NULL, NULL};

/* FUZZ_TRACE=1: print each call as it is made (to turn a crash file into a test). */
static void trace(const char *fmt, ...) {
    static int on = -1;
    if (on < 0) on = getenv("FUZZ_TRACE") != NULL;
    if (!on) return;
    va_list args;
    va_start(args, fmt);
    vfprintf(stderr, fmt, args);
    va_end(args);
}

static void trace_values(const char *what, const fmi2ValueReference *vr, size_t n, const fmi2Real *reals,
                         const fmi2Integer *ints, const fmi2Boolean *bools, const fmi2String *strings) {
    trace("%s(", what);
    for (size_t i = 0; i < n; ++i) {
        if (reals) trace("%s%u=%.17g", i ? ", " : "", vr[i], reals[i]);
        else if (ints) trace("%s%u=%d", i ? ", " : "", vr[i], ints[i]);
        else if (bools) trace("%s%u=%d", i ? ", " : "", vr[i], bools[i]);
        else if (strings) trace("%s%u='%s'", i ? ", " : "", vr[i], strings[i]);
        else trace("%s%u", i ? ", " : "", vr[i]);
    }
    trace(")\n");
}

/* ---- instances ---- */

typedef struct {
    fmi2Component c;
    int dead; /* returned fmi2Fatal: call nothing but fmi2FreeInstance at the end */
    fmi2FMUstate states[N_STATES];
    fmi2Real time;
} Slot;

static fmi2Status seen(Slot *s, fmi2Status status) {
    if (status < fmi2OK || status > fmi2Pending) {
        fprintf(stderr, "invalid fmi2Status %d\n", (int)status);
        abort();
    }
    if (status == fmi2Fatal) s->dead = 1;
    return status;
}

static void free_slot(Slot *s) {
    if (!s->c) return;
    if (!s->dead)
        for (int k = 0; k < N_STATES; ++k)
            if (s->states[k]) seen(s, fmi2FreeFMUstate(s->c, &s->states[k]));
    fmi2FreeInstance(s->c);
    memset(s, 0, sizeof *s);
}

static void instantiate(Slot *s, Reader *r) {
    free_slot(s);
    uint8_t flags = u8(r);
    fmi2Type type = (flags & 0x30) == 0x30 ? fmi2ModelExchange : fmi2CoSimulation;
    const char *guid = (flags & 0x0c) == 0x0c ? "{00000000-0000-0000-0000-000000000000}" : FUZZ_GUID;
    const char *location = (flags & 0x40) ? "" : FUZZ_RESOURCES;
    s->c = fmi2Instantiate((flags & 0x80) ? "" : "fuzz", type, guid, location, &CALLBACKS,
                           fmi2False, (flags & 1) ? fmi2True : fmi2False);
    trace("fmi2Instantiate(type=%d, guid=%s) -> %p\n", (int)type, guid, s->c);
}

static void serialize_round_trip(Slot *s, Reader *r) {
    int k = u8(r) % N_STATES;
    if (!s->states[k]) return;
    size_t size = 0;
    if (seen(s, fmi2SerializedFMUstateSize(s->c, s->states[k], &size)) > fmi2Warning) return;
    if (size > (1u << 20)) abort(); /* a state of a scalar filter has no business being this big */
    size_t extra = u8(r) % 16, cut = u8(r) % 4 == 0 ? u8(r) % (size + 1) : 0;
    size_t n = size + extra - cut; /* the size the deserializer is told, and the buffer's size */
    fmi2Byte *bytes = calloc(size + extra + 1, 1);
    if (seen(s, fmi2SerializeFMUstate(s->c, s->states[k], bytes, size)) <= fmi2Warning) {
        for (uint8_t flips = u8(r) % 8; flips && size; --flips) bytes[u32(r) % size] ^= (fmi2Byte)u8(r);
        if (u8(r) % 3 == 0 && size >= 8) { /* a double inside the state set to NaN/inf/raw */
            double d = real_value(r);
            memcpy(bytes + (u32(r) % (size - 7)), &d, sizeof d);
        }
        int target = u8(r) % N_STATES;
        trace("fmi2DeSerializeFMUstate(%zu of %zu bytes, corrupted) into state %d\n", n, size, target);
        fmi2FMUstate restored = s->states[target]; /* deserialize into an existing state or a new one */
        if (seen(s, fmi2DeSerializeFMUstate(s->c, bytes, n, &restored)) <= fmi2Warning)
            s->states[target] = restored;
    }
    free(bytes);
}

static void call(Slot *slots, Reader *r) {
    /* every call: opcode, instance slot, value-reference count, value references, then its own bytes */
    uint8_t op = u8(r);
    Slot *s = &slots[u8(r) % N_SLOTS];
    fmi2ValueReference vr[MAX_VALUES];
    size_t n = u8(r) % (MAX_VALUES + 1);
    for (size_t i = 0; i < n; ++i) vr[i] = value_reference(r);
    if (op % 24 == 0) { instantiate(s, r); return; }
    if (!s->c || s->dead) return;
    fmi2Component c = s->c;
    fmi2Real reals[MAX_VALUES];
    fmi2Integer ints[MAX_VALUES];
    fmi2Boolean bools[MAX_VALUES];
    fmi2String strings[MAX_VALUES];
    char scratch[MAX_VALUES][64];
    switch (op % 24) {
    case 1: trace("fmi2FreeInstance (slot %d)\n", (int)(s - slots)); free_slot(s); break;
    case 2: {
        fmi2Boolean tol_defined = u8(r) & 1, stop_defined = u8(r) & 1;
        double tol = real_value(r), start = real_value(r), stop = real_value(r);
        trace("fmi2SetupExperiment(tol %d %.17g, start %.17g, stop %d %.17g)\n", tol_defined, tol, start,
              stop_defined, stop);
        if (seen(s, fmi2SetupExperiment(c, tol_defined, tol, start, stop_defined, stop)) <= fmi2Warning)
            s->time = start;
        break;
    }
    case 3: trace("fmi2EnterInitializationMode\n"); seen(s, fmi2EnterInitializationMode(c)); break;
    case 4: trace("fmi2ExitInitializationMode\n"); seen(s, fmi2ExitInitializationMode(c)); break;
    case 5: case 6: case 7: /* the common case: inputs and parameters */
        for (size_t i = 0; i < n; ++i) reals[i] = real_value(r);
        trace_values("fmi2SetReal", vr, n, reals, NULL, NULL, NULL);
        seen(s, fmi2SetReal(c, vr, n, reals));
        break;
    case 8:
        for (size_t i = 0; i < n; ++i) ints[i] = (fmi2Integer)u32(r);
        trace_values("fmi2SetInteger", vr, n, NULL, ints, NULL, NULL);
        seen(s, fmi2SetInteger(c, vr, n, ints));
        break;
    case 9:
        for (size_t i = 0; i < n; ++i) bools[i] = (u8(r) % 4 == 0) ? (fmi2Boolean)u32(r) : (u8(r) & 1);
        trace_values("fmi2SetBoolean", vr, n, NULL, NULL, bools, NULL);
        seen(s, fmi2SetBoolean(c, vr, n, bools));
        break;
    case 10:
        for (size_t i = 0; i < n; ++i) strings[i] = string_value(r, scratch[i], sizeof scratch[i]);
        trace_values("fmi2SetString", vr, n, NULL, NULL, NULL, strings);
        seen(s, fmi2SetString(c, vr, n, strings));
        break;
    case 11: seen(s, fmi2GetReal(c, vr, n, reals)); break;
    case 12: seen(s, fmi2GetInteger(c, vr, n, ints)); break;
    case 13: seen(s, fmi2GetBoolean(c, vr, n, bools)); break;
    case 14:
        memset(strings, 0, sizeof strings);
        if (seen(s, fmi2GetString(c, vr, n, strings)) <= fmi2Warning)
            for (size_t i = 0; i < n; ++i) if (strings[i]) (void)strlen(strings[i]);
        break;
    case 15: case 16: { /* doStep: mostly from the FMU's time, sometimes anything */
        uint8_t k = u8(r);
        double h = (k < 160) ? 1e-3 * (1 + k % 7) * ((k & 8) ? 0.25 : 1.0) : real_value(r);
        double t = (u8(r) < 200) ? s->time : real_value(r);
        trace("fmi2DoStep(%.17g, %.17g)\n", t, h);
        if (seen(s, fmi2DoStep(c, t, h, u8(r) & 1)) <= fmi2Warning) s->time = t + h;
        break;
    }
    case 17: { /* up to 256 contiguous 1 ms steps with the inputs held: reaches the move and beyond */
        int count = 1 + u8(r);
        trace("fmi2DoStep x %d of 1 ms from %.17g\n", count, s->time);
        for (int i = 0; i < count && !s->dead; ++i) {
            if (seen(s, fmi2DoStep(c, s->time, 1e-3, fmi2False)) > fmi2Warning) break;
            s->time += 1e-3;
        }
        break;
    }
    case 18: {
        int k = u8(r) % N_STATES;
        trace("fmi2GetFMUstate(state %d)\n", k);
        seen(s, fmi2GetFMUstate(c, &s->states[k])); /* NULL: new state; else: overwrite it */
        break;
    }
    case 19: {
        int k = u8(r) % N_STATES;
        if (s->states[k]) { trace("fmi2SetFMUstate(state %d)\n", k); seen(s, fmi2SetFMUstate(c, s->states[k])); }
        break;
    }
    case 20: {
        int k = u8(r) % N_STATES;
        if (s->states[k]) seen(s, fmi2FreeFMUstate(c, &s->states[k]));
        s->states[k] = NULL;
        break;
    }
    case 21: serialize_round_trip(s, r); break;
    case 22:
        switch (u8(r) % 3) {
        case 0: trace("fmi2Reset\n"); seen(s, fmi2Reset(c)); break;
        case 1: trace("fmi2Terminate\n"); seen(s, fmi2Terminate(c)); break;
        default: seen(s, fmi2CancelStep(c)); break;
        }
        break;
    default: { /* 23: logging, status queries, derivatives */
        fmi2Status st;
        fmi2Real rv;
        fmi2Integer iv;
        fmi2Boolean bv;
        fmi2String sv = NULL;
        fmi2Integer order[MAX_VALUES];
        for (size_t i = 0; i < n; ++i) { order[i] = (fmi2Integer)(u8(r) % 3); reals[i] = real_value(r); }
        const fmi2String categories[] = {"logAll", "logError", "nonsense"};
        switch (u8(r) % 10) {
        case 8: (void)strlen(fmi2GetVersion()); (void)strlen(fmi2GetTypesPlatform()); break;
        case 9: {
            fmi2ValueReference z[MAX_VALUES];
            fmi2Real dz[MAX_VALUES];
            size_t nz = u8(r) % (MAX_VALUES + 1);
            for (size_t i = 0; i < nz; ++i) z[i] = value_reference(r);
            seen(s, fmi2GetDirectionalDerivative(c, z, nz, vr, n, reals, dz));
            break;
        }
        case 0: seen(s, fmi2SetDebugLogging(c, u8(r) & 1, u8(r) % 4, categories)); break;
        case 1: seen(s, fmi2GetStatus(c, (fmi2StatusKind)(u8(r) % 4), &st)); break;
        case 2: seen(s, fmi2GetRealStatus(c, (fmi2StatusKind)(u8(r) % 4), &rv)); break;
        case 3: seen(s, fmi2GetIntegerStatus(c, (fmi2StatusKind)(u8(r) % 4), &iv)); break;
        case 4: seen(s, fmi2GetBooleanStatus(c, (fmi2StatusKind)(u8(r) % 4), &bv)); break;
        case 5:
            if (seen(s, fmi2GetStringStatus(c, (fmi2StatusKind)(u8(r) % 4), &sv)) <= fmi2Warning && sv)
                (void)strlen(sv);
            break;
        case 6: seen(s, fmi2SetRealInputDerivatives(c, vr, n, order, reals)); break;
        default: seen(s, fmi2GetRealOutputDerivatives(c, vr, n, order, reals)); break;
        }
        break;
    }
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size) {
    Reader r = {data, data + size};
    Slot slots[N_SLOTS];
    memset(slots, 0, sizeof slots);
    for (int k = 0; k < MAX_CALLS && more(&r); ++k) call(slots, &r);
    for (int k = 0; k < N_SLOTS; ++k) free_slot(&slots[k]);
    return 0;
}
