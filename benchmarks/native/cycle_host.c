/* A native FMI 2.0 host that times one FMU's communication cycle (benchmarks/bench_out_of_process.py): setReal
 * of its Real inputs, doStep, getReal of its Real outputs, CYCLES times after WARM cycles, on one thread.
 *
 * usage: cycle_host FMU_DIR MODEL_ID GUID H CYCLES IN_VRS OUT_VRS   (VRS: comma-separated valueReferences)
 *
 * Prints "wall_ns cpu_ns" per cycle (CLOCK_MONOTONIC, and this thread's CLOCK_THREAD_CPUTIME_ID).
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef void *Component;
typedef void (*Logger)(void *, const char *, int, const char *, const char *, ...);
typedef struct {
    Logger logger;
    void *(*allocate)(size_t, size_t);
    void (*release)(void *);
    void *step_finished;
    void *environment;
} Callbacks;

static void logger(void *env, const char *name, int status, const char *category, const char *message, ...)
{
    (void)env;
    if (status > 1) fprintf(stderr, "[%s] %s: %s\n", name, category, message);
}

static int parse(const char *text, unsigned *out, int max)
{
    int n = 0;
    for (const char *p = text; *p && n < max; n++) {
        out[n] = (unsigned)strtoul(p, (char **)&p, 10);
        if (*p == ',') p++;
    }
    return n;
}

static double seconds(clockid_t clock)
{
    struct timespec t;
    clock_gettime(clock, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

#define LOAD(name) ((void *)dlsym(lib, name))
int main(int argc, char **argv)
{
    if (argc != 8) {
        fprintf(stderr, "usage: cycle_host FMU_DIR MODEL_ID GUID H CYCLES IN_VRS OUT_VRS\n");
        return 2;
    }
    char path[4096], resources[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", argv[1], argv[2]);
    snprintf(resources, sizeof resources, "file://%s/resources", argv[1]);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) return fprintf(stderr, "%s\n", dlerror()), 1;
    Component (*instantiate)(const char *, int, const char *, const char *, const Callbacks *, int, int) =
        LOAD("fmi2Instantiate");
    int (*setup)(Component, int, double, double, int, double) = LOAD("fmi2SetupExperiment");
    int (*enter)(Component) = LOAD("fmi2EnterInitializationMode"), (*leave)(Component) = LOAD("fmi2ExitInitializationMode");
    int (*set)(Component, const unsigned *, size_t, const double *) = LOAD("fmi2SetReal");
    int (*get)(Component, const unsigned *, size_t, double *) = LOAD("fmi2GetReal");
    int (*step)(Component, double, double, int) = LOAD("fmi2DoStep");
    void (*release)(Component) = LOAD("fmi2FreeInstance");
    Callbacks callbacks = {logger, calloc, free, NULL, NULL};
    Component c = instantiate(argv[2], 1, argv[3], resources, &callbacks, 0, 0);
    if (!c || setup(c, 0, 0, 0, 0, 0) || enter(c) || leave(c)) return fprintf(stderr, "cannot start\n"), 1;
    unsigned ins[256], outs[256];
    int nin = parse(argv[6], ins, 256), nout = parse(argv[7], outs, 256);
    double h = atof(argv[4]), t = 0, u[256], y[256];
    long cycles = atol(argv[5]), warm = cycles / 10 + 10;
    double wall = 0, cpu = 0;
    for (long k = 0; k < warm + cycles; k++) {
        if (k == warm) wall = seconds(CLOCK_MONOTONIC), cpu = seconds(CLOCK_THREAD_CPUTIME_ID);
        for (int i = 0; i < nin; i++) u[i] = 0.001 * (double)(k % 100);
        if (set(c, ins, (size_t)nin, u) || step(c, t, h, 1) || get(c, outs, (size_t)nout, y))
            return fprintf(stderr, "a call failed at cycle %ld\n", k), 1;
        t += h;
    }
    wall = seconds(CLOCK_MONOTONIC) - wall;
    cpu = seconds(CLOCK_THREAD_CPUTIME_ID) - cpu;
    printf("%.1f %.1f\n", 1e9 * wall / (double)cycles, 1e9 * cpu / (double)cycles);
    release(c);
    return 0;
}
