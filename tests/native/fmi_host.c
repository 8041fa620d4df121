/* A minimal native FMI co-simulation host with no Python in it (tests/test_native.py), compiled as an
 * FMI 2.0 host (-DHOST_FMI_VERSION=2) or an FMI 3.0 one (-DHOST_FMI_VERSION=3).
 *
 * usage: fmi_host [--runs K] [--rss] [--quiet] [--threads] [--rates] [--preload LIB MODE] [--fork K] FMU_DIR MODEL_ID
 *        GUID STEPS H VR[:N][,VR[:N]...] [FMU_DIR ...]
 *
 * --preload loads the library LIB before any FMU, as a host that embeds a Python of its own does: MODE is
 * local or global (RTLD_LOCAL or RTLD_GLOBAL), with "-started" (local-started, global-started) its Python
 * also initialized (Py_InitializeEx(0), then the GIL released).
 *
 * Each FMU (an extracted folder) is loaded with dlopen(RTLD_NOW | RTLD_LOCAL), as FMI tools do; K times it
 * is instantiated, initialized at t = 0, stepped STEPS times by H, its Real (FMI 3.0: Float64) variables VR
 * read (N values of an FMI 3.0 array), terminated and freed. With --threads every FMU runs in a thread of its
 * own, all at once (libcosim steps its slaves so). Prints "MODEL_ID run value ..." per run (%.17g; of the first
 * and the last run only past 100 runs) and the FMUs' log on stderr. With --rss it prints, at the end,
 * "MODEL_ID rss KB0 KB1 N": the resident set after run 100 (after run 1 with fewer runs) and after the last,
 * N runs apart. --quiet instantiates with loggingOn false (errors must reach the logger all the same). --rates
 * (FMI 2.0) reads the variables' first derivatives too (fmi2GetRealOutputDerivatives), printed after the
 * values. Exit status 0, or 1 when an FMI call failed; an instantiation that returns NULL is
 * reported on stderr and the host goes on with the next run.
 *
 * --fork K (with --threads) forks the host once every FMU has made K steps, and again four times, while the
 * threads go on stepping, as a multithreaded host that spawns workers does: each child (one thread) runs the
 * first FMU once for K steps, prints its values as run -1, and exits with its status (by _exit, and every other
 * child by exit, which runs the atexit handlers the FMUs registered); the parent waits for it
 * at most 60 s (then kills it and fails: "fork child hung").
 */
#include <dlfcn.h>
#include <pthread.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#define MAX_VALUES 1024 /* a K_r of 8 robots is 512 */
#define OUT_SIZE (4 * MAX_VALUES * 26) /* two runs' lines of values and their rates, 26 characters each */
#define WARM_RUNS 100 /* runs before the resident set is first read (allocator arenas, caches) */

typedef struct {
    const char *dir, *id, *guid;
    int steps, runs, nvr, nvalues, failed;
    long rss[2]; /* kB after the warm-up and after the last run */
    int logging; /* loggingOn of the instantiation */
    int rates; /* read the first derivatives too (FMI 2.0) */
    int forked; /* the --fork child's run */
    int stepped; /* steps made in the run under way (atomic: --fork reads it) */
    double h;
    unsigned vr[MAX_VALUES];
    size_t count[MAX_VALUES];
    char out[OUT_SIZE];
    size_t used;
} Job;

typedef int Status; /* OK, Warning, Discard, Error, Fatal (, Pending) */

static void *lib_symbol(void *lib, const char *name, Job *job)
{
    void *f = dlsym(lib, name);
    if (!f) { fprintf(stderr, "%s: no %s\n", job->id, name); job->failed = 1; }
    return f;
}

#define SYMBOL(type, name) __typeof__(type) name = (__typeof__(type))lib_symbol(lib, #name, job)
#define CHECK(call)                                                                                 \
    do {                                                                                            \
        Status s_ = (call);                                                                         \
        if (s_ > 1) { fprintf(stderr, "%s: %s returned %d\n", job->id, #call, s_); job->failed = 1; return; } \
    } while (0)

static long resident_kb(void)
{
    long pages = 0, resident = 0;
    FILE *f = fopen("/proc/self/statm", "r");
    if (f) {
        if (fscanf(f, "%ld %ld", &pages, &resident) != 2) resident = 0;
        fclose(f);
    }
    return resident * 4;
}

/* printf onto the job's output; a line that does not fit fails the job (instead of writing past it) */
static void append(Job *job, const char *format, ...)
{
    if (job->used >= sizeof job->out) return;
    va_list args;
    va_start(args, format);
    int n = vsnprintf(job->out + job->used, sizeof job->out - job->used, format, args);
    va_end(args);
    if (n < 0 || (size_t)n >= sizeof job->out - job->used) {
        fprintf(stderr, "%s: more output than the host keeps (%d bytes)\n", job->id, OUT_SIZE);
        job->failed = 1;
        job->used = sizeof job->out;
        return;
    }
    job->used += (size_t)n;
}

/* After run r of the job: its values (the first and last run only, past WARM_RUNS runs), its resident set. */
static void print_values(Job *job, int run, const double *values)
{
    if (job->forked) run = -1;
    const int warm = job->runs > 2 * WARM_RUNS ? WARM_RUNS - 1 : 0;
    if (run == warm) job->rss[0] = resident_kb();
    if (run == job->runs - 1) job->rss[1] = resident_kb();
    if (job->runs > WARM_RUNS && run != 0 && run != job->runs - 1) return;
    append(job, "%s %d", job->id, run);
    for (int i = 0; i < job->nvalues * (job->rates ? 2 : 1); i++) append(job, " %.17g", values[i]);
    append(job, "\n");
}

#if HOST_FMI_VERSION == 2
static void logger(void *env, const char *name, Status status, const char *category, const char *message, ...)
{
    (void)env;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s] status %d %s: ", name ? name : "?", status, category ? category : "");
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

typedef struct {
    void (*logger)(void *, const char *, Status, const char *, const char *, ...);
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, Status);
    void *componentEnvironment;
} Callbacks;

static void run(Job *job)
{
    char path[4096], uri[4200];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", job->dir, job->id);
    snprintf(uri, sizeof uri, "file://%s/resources", job->dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); job->failed = 1; return; }
    SYMBOL(void *(*)(const char *, int, const char *, const char *, const Callbacks *, int, int), fmi2Instantiate);
    SYMBOL(Status (*)(void *, int, double, double, int, double), fmi2SetupExperiment);
    SYMBOL(Status (*)(void *), fmi2EnterInitializationMode);
    SYMBOL(Status (*)(void *), fmi2ExitInitializationMode);
    SYMBOL(Status (*)(void *, double, double, int), fmi2DoStep);
    SYMBOL(Status (*)(void *, const unsigned *, size_t, double *), fmi2GetReal);
    SYMBOL(Status (*)(void *), fmi2Terminate);
    SYMBOL(void (*)(void *), fmi2FreeInstance);
    if (job->failed) return;
    Callbacks callbacks = {logger, calloc, free, NULL, NULL};
    for (int r = 0; r < job->runs; r++) {
        void *c = fmi2Instantiate(job->id, 1 /* fmi2CoSimulation */, job->guid, uri, &callbacks, 0, job->logging);
        if (!c) { fprintf(stderr, "%s: fmi2Instantiate returned NULL\n", job->id); continue; }
        CHECK(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0));
        CHECK(fmi2EnterInitializationMode(c));
        CHECK(fmi2ExitInitializationMode(c));
        for (int k = 0; k < job->steps; k++) {
            CHECK(fmi2DoStep(c, k * job->h, job->h, 1));
            __atomic_store_n(&job->stepped, k + 1, __ATOMIC_RELEASE);
        }
        double values[2 * MAX_VALUES];
        CHECK(fmi2GetReal(c, job->vr, (size_t)job->nvr, values));
        if (job->rates) {
            SYMBOL(Status (*)(void *, const unsigned *, size_t, const int *, double *), fmi2GetRealOutputDerivatives);
            int order[MAX_VALUES];
            for (int i = 0; i < job->nvr; i++) order[i] = 1;
            if (job->failed) return;
            CHECK(fmi2GetRealOutputDerivatives(c, job->vr, (size_t)job->nvr, order, values + job->nvr));
        }
        print_values(job, r, values);
        CHECK(fmi2Terminate(c));
        fmi2FreeInstance(c);
    }
}
#elif HOST_FMI_VERSION == 3
static void logger(void *env, Status status, const char *category, const char *message)
{
    fprintf(stderr, "[%s] status %d %s: %s\n", (const char *)env, status, category ? category : "", message);
}

static void run(Job *job)
{
    char path[4096], resources[4200];
    snprintf(path, sizeof path, "%s/binaries/x86_64-linux/%s.so", job->dir, job->id);
    snprintf(resources, sizeof resources, "%s/resources/", job->dir);
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen: %s\n", dlerror()); job->failed = 1; return; }
    typedef void (*Log)(void *, Status, const char *, const char *);
    SYMBOL(void *(*)(const char *, const char *, const char *, int, int, int, int, const unsigned *, size_t, void *,
                     Log, void *), fmi3InstantiateCoSimulation);
    SYMBOL(Status (*)(void *, int, double, double, int, double), fmi3EnterInitializationMode);
    SYMBOL(Status (*)(void *), fmi3ExitInitializationMode);
    SYMBOL(Status (*)(void *, double, double, int, int *, int *, int *, double *), fmi3DoStep);
    SYMBOL(Status (*)(void *, const unsigned *, size_t, double *, size_t), fmi3GetFloat64);
    SYMBOL(Status (*)(void *), fmi3Terminate);
    SYMBOL(void (*)(void *), fmi3FreeInstance);
    if (job->failed) return;
    for (int r = 0; r < job->runs; r++) {
        void *c = fmi3InstantiateCoSimulation(job->id, job->guid, resources, 0, job->logging, 0, 0, NULL, 0,
                                              (void *)job->id, logger, NULL);
        if (!c) { fprintf(stderr, "%s: fmi3InstantiateCoSimulation returned NULL\n", job->id); continue; }
        CHECK(fmi3EnterInitializationMode(c, 0, 0.0, 0.0, 0, 0.0));
        CHECK(fmi3ExitInitializationMode(c));
        for (int k = 0; k < job->steps; k++) {
            int event = 0, stop = 0, early = 0;
            double last = 0.0;
            CHECK(fmi3DoStep(c, k * job->h, job->h, 1, &event, &stop, &early, &last));
            __atomic_store_n(&job->stepped, k + 1, __ATOMIC_RELEASE);
        }
        double values[MAX_VALUES];
        CHECK(fmi3GetFloat64(c, job->vr, (size_t)job->nvr, values, (size_t)job->nvalues));
        print_values(job, r, values);
        CHECK(fmi3Terminate(c));
        fmi3FreeInstance(c);
    }
}
#else
#error HOST_FMI_VERSION must be 2 or 3
#endif

static void *thread_main(void *job) { run(job); return NULL; }

/* --fork: fork now; the child runs a copy of job once for steps and exits (by exit where clean_exit, else
 * _exit); 0 when it exited 0 within 60 s. */
static int fork_and_run(const Job *job, int steps, int clean_exit)
{
    fflush(stdout);
    fflush(stderr);
    pid_t pid = fork();
    if (pid < 0) { perror("fork"); return 1; }
    if (pid == 0) {
        Job *copy = calloc(1, sizeof *copy);
        *copy = *job;
        copy->runs = 1, copy->steps = steps, copy->forked = 1, copy->used = 0, copy->failed = 0;
        run(copy);
        fputs(copy->out, stdout);
        fflush(stdout);
        if (clean_exit) exit(copy->failed);
        _exit(copy->failed);
    }
    int status = 0;
    for (int waited = 0; waited < 6000; waited++) {
        if (waitpid(pid, &status, WNOHANG) == pid)
            return WIFEXITED(status) ? WEXITSTATUS(status) : (fprintf(stderr, "fork child: signal %d\n",
                                                                       WTERMSIG(status)), 1);
        nanosleep(&(struct timespec){0, 10000000}, NULL);
    }
    kill(pid, SIGKILL);
    waitpid(pid, &status, 0);
    fprintf(stderr, "fork child hung\n");
    return 1;
}

/* --preload LIB MODE (see the usage above); 0 when done. */
static int preload(const char *lib, const char *mode)
{
    int global = strncmp(mode, "global", 6) == 0;
    void *handle = dlopen(lib, RTLD_NOW | (global ? RTLD_GLOBAL : RTLD_LOCAL));
    if (!handle) { fprintf(stderr, "preload: %s\n", dlerror()); return 1; }
    if (strstr(mode, "-started")) {
        void (*initialize)(int) = (void (*)(int))dlsym(handle, "Py_InitializeEx");
        void *(*save_thread)(void) = (void *(*)(void))dlsym(handle, "PyEval_SaveThread");
        if (!initialize || !save_thread) { fprintf(stderr, "preload: %s is no libpython\n", lib); return 1; }
        initialize(0);
        save_thread();
    }
    return 0;
}

int main(int argc, char **argv)
{
    int runs = 1, threads = 0, rss = 0, logging = 1, rates = 0, fork_after = -1, a = 1;
    for (; a < argc && strncmp(argv[a], "--", 2) == 0; a++) {
        if (strcmp(argv[a], "--threads") == 0) threads = 1;
        else if (strcmp(argv[a], "--rss") == 0) rss = 1;
        else if (strcmp(argv[a], "--quiet") == 0) logging = 0;
        else if (strcmp(argv[a], "--rates") == 0) rates = 1;
        else if (strcmp(argv[a], "--runs") == 0 && a + 1 < argc) runs = atoi(argv[++a]);
        else if (strcmp(argv[a], "--fork") == 0 && a + 1 < argc) fork_after = atoi(argv[++a]);
        else if (strcmp(argv[a], "--preload") == 0 && a + 2 < argc) {
            if (preload(argv[a + 1], argv[a + 2])) return 2;
            a += 2;
        }
        else { fprintf(stderr, "unknown option %s\n", argv[a]); return 2; }
    }
    int n = (argc - a) / 6;
    if (n < 1 || n > 64 || (argc - a) % 6) {
        fprintf(stderr, "usage: fmi_host [--runs K] [--rss] [--quiet] [--threads] [--rates] [--preload LIB MODE] [--fork K] DIR ID GUID STEPS "
                "H VR,..."
                " [DIR ...]\n");
        return 2;
    }
    Job *jobs = calloc((size_t)n, sizeof *jobs);
    for (int j = 0; j < n; j++, a += 6) {
        Job *job = &jobs[j];
        job->dir = argv[a], job->id = argv[a + 1], job->guid = argv[a + 2];
        job->steps = atoi(argv[a + 3]), job->h = atof(argv[a + 4]), job->runs = runs, job->logging = logging;
        job->rates = rates;
        for (char *save = NULL, *p = strtok_r(argv[a + 5], ",", &save); p && job->nvr < MAX_VALUES;
             p = strtok_r(NULL, ",", &save)) {
            char *colon = strchr(p, ':');
            job->vr[job->nvr] = (unsigned)strtoul(p, NULL, 10);
            job->count[job->nvr] = colon ? strtoul(colon + 1, NULL, 10) : 1;
            job->nvalues += (int)job->count[job->nvr++];
        }
        if (job->nvalues > MAX_VALUES) { fprintf(stderr, "at most %d values\n", MAX_VALUES); return 2; }
    }
    pthread_t tid[64];
    for (int j = 0; j < n; j++) {
        if (threads) pthread_create(&tid[j], NULL, thread_main, &jobs[j]);
        else run(&jobs[j]);
    }
    int failed = 0;
    if (fork_after >= 0) {
        for (int j = 0, waited = 0; j < n && waited < 60000; waited++) {
            if (__atomic_load_n(&jobs[j].stepped, __ATOMIC_ACQUIRE) >= fork_after) j++;
            else nanosleep(&(struct timespec){0, 1000000}, NULL);
        }
        for (int f = 0; f < 5; f++) failed |= fork_and_run(&jobs[0], fork_after, f % 2);
    }
    for (int j = 0; j < n; j++) {
        if (threads) pthread_join(tid[j], NULL);
        fputs(jobs[j].out, stdout);
        if (rss) {
            const int warm = runs > 2 * WARM_RUNS ? WARM_RUNS - 1 : 0;
            printf("%s rss %ld %ld %d\n", jobs[j].id, jobs[j].rss[0], jobs[j].rss[1], runs - 1 - warm);
        }
        failed |= jobs[j].failed;
    }
    fflush(stdout);
    free(jobs);
    return failed;
}
