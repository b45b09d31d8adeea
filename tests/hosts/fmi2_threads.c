/*
 * fmi2_threads.c - a C host (no Python in the process) that runs one instance of an FMU in each
 * of N threads at the same time: instantiate, initialize, STEPS steps of H seconds with the real
 * input VR set to a ramp, then prints each thread's final value of the real output OUT_VR.
 *
 *   fmi2_threads LIBRARY RESOURCE_URI GUID THREADS STEPS H IN_VR OUT_VR
 *
 * Checks that an FMU binary which starts an embedded interpreter lets other threads call in
 * (the plant's bridge releases the GIL after starting Python) and that concurrent
 * fmi2Instantiate calls from one folder all find the model. Exit 0: every thread ran every call
 * with fmi2OK; 1: a call failed (printed); 2: usage or load error.
 *
 * Build: gcc -std=c99 -Wall -Wextra -Werror -O2 -I<fmpy>/c-code fmi2_threads.c -o fmi2_threads -ldl -lpthread
 */
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

#include "fmi2Functions.h"

#define MAX_THREADS 16

static void *library;
static const char *resources, *guid;
static long steps;
static double h;
static fmi2ValueReference in_vr, out_vr;

typedef struct {
    char name[16];
    double out;
    const char *failed; /* the call that did not return fmi2OK, or NULL */
} Job;

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    va_list args;
    (void)env;
    va_start(args, message);
    fprintf(stderr, "[%d] %s %s: ", (int)status, instance ? instance : "?", category ? category : "");
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static void *symbol(const char *name)
{
    void *f = dlsym(library, name);
    if (!f) {
        fprintf(stderr, "fmi2_threads: %s not exported\n", name);
        exit(2);
    }
    return f;
}

#define CALL(job, expression, what)                                                                \
    if ((expression) != fmi2OK) {                                                                  \
        (job)->failed = (what);                                                                    \
        return NULL;                                                                               \
    }

static void *run(void *arg)
{
    Job *job = arg;
    fmi2InstantiateTYPE *instantiate = (fmi2InstantiateTYPE *)symbol("fmi2Instantiate");
    fmi2SetupExperimentTYPE *setup = (fmi2SetupExperimentTYPE *)symbol("fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enter = (fmi2EnterInitializationModeTYPE *)symbol("fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *leave = (fmi2ExitInitializationModeTYPE *)symbol("fmi2ExitInitializationMode");
    fmi2SetRealTYPE *set_real = (fmi2SetRealTYPE *)symbol("fmi2SetReal");
    fmi2GetRealTYPE *get_real = (fmi2GetRealTYPE *)symbol("fmi2GetReal");
    fmi2DoStepTYPE *do_step = (fmi2DoStepTYPE *)symbol("fmi2DoStep");
    fmi2FreeInstanceTYPE *free_instance = (fmi2FreeInstanceTYPE *)symbol("fmi2FreeInstance");
    long k;
    fmi2Component c = instantiate(job->name, fmi2CoSimulation, guid, resources, &callbacks, fmi2False, fmi2False);
    if (!c) {
        job->failed = "fmi2Instantiate";
        return NULL;
    }
    CALL(job, setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment")
    CALL(job, enter(c), "fmi2EnterInitializationMode")
    CALL(job, leave(c), "fmi2ExitInitializationMode")
    for (k = 0; k < steps; k++) {
        double u = 0.05 * (double)k / (double)steps; /* a ramp: every thread the same */
        CALL(job, set_real(c, &in_vr, 1, &u), "fmi2SetReal")
        CALL(job, do_step(c, (double)k * h, h, fmi2True), "fmi2DoStep")
    }
    CALL(job, get_real(c, &out_vr, 1, &job->out), "fmi2GetReal")
    free_instance(c);
    return NULL;
}

int main(int argc, char **argv)
{
    pthread_t threads[MAX_THREADS];
    Job jobs[MAX_THREADS];
    int n, i, failed = 0;
    if (argc != 9) {
        fputs("usage: fmi2_threads LIBRARY RESOURCE_URI GUID THREADS STEPS H IN_VR OUT_VR\n", stderr);
        return 2;
    }
    if (!(library = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL))) {
        fprintf(stderr, "fmi2_threads: %s\n", dlerror());
        return 2;
    }
    resources = argv[2];
    guid = argv[3];
    n = atoi(argv[4]);
    steps = atol(argv[5]);
    h = atof(argv[6]);
    in_vr = (fmi2ValueReference)strtoul(argv[7], NULL, 10);
    out_vr = (fmi2ValueReference)strtoul(argv[8], NULL, 10);
    if (n < 1 || n > MAX_THREADS || steps < 1 || !(h > 0.0)) {
        fputs("fmi2_threads: THREADS in 1..16, STEPS >= 1, H > 0\n", stderr);
        return 2;
    }
    for (i = 0; i < n; i++) {
        snprintf(jobs[i].name, sizeof jobs[i].name, "T%d", i);
        jobs[i].out = 0.0;
        jobs[i].failed = NULL;
        if (pthread_create(&threads[i], NULL, run, &jobs[i]) != 0) return 2;
    }
    for (i = 0; i < n; i++) pthread_join(threads[i], NULL);
    for (i = 0; i < n; i++) {
        if (jobs[i].failed) {
            printf("%s failed in %s\n", jobs[i].name, jobs[i].failed);
            failed = 1;
        } else {
            printf("%s %.17g\n", jobs[i].name, jobs[i].out);
        }
    }
    return failed;
}
