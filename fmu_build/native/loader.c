/* hsi-cosim's FMU loader: the binary a host loads as binaries/<platform>/<modelIdentifier>.so.
 *
 * pythonfmu's export library (beside this one, as <modelIdentifier>_pythonfmu.so) calls into a Python
 * interpreter it does not link: in a Python host (FMPy, libcosimpy, ecospy) that is the host's, and in a
 * native host there is none, so the host's dlopen fails on its first Py symbol. This library has no Python
 * symbols. At the first instantiation it finds the host's interpreter, or starts one on the Python
 * environment the FMU was built from (resources/python_environment.txt, written by fmu_build), or on the one
 * that HSI_COSIM_PYTHON names; then it loads pythonfmu's library and forwards the FMI functions to it.
 * When no usable Python is found, the instantiation returns NULL with one line in the host's log.
 *
 * Forwarding is an indirect jump (one trampoline per FMI function, below), so it needs no signatures and
 * costs a few nanoseconds. The interpreter this library starts is never finalized: it lives until the
 * process exits (pythonfmu's libraries share it, and Python cannot be restarted in one process).
 *
 * At exit this library calls pythonfmu's finalizePythonInterpreter before pythonfmu's static destructors
 * run: pythonfmu 0.7.0 and pythonfmu3 0.3.4 call it from a library destructor that runs after exit() has
 * destroyed the shared_ptr it resets, a use after free that aborted hosts at exit (docs/fmus.md).
 *
 * The interpreter is found or started by python_env.c; getReal/setReal and doStep are served by direct.c and
 * wrapped.c. Out of process (remote.h: HSI_COSIM_OUT_OF_PROCESS=1, or a host whose own Python cannot run the
 * FMU), the forwarding pointers are remote_fmi<2|3>.c's instead, and each instance's model runs in a worker
 * process that loads this same library in process (worker.c). Compiled by fmu_build with -DHSI_FMI_VERSION=2
 * or 3 against the building Python's headers, without linking libpython: every Python function is looked up with
 * dlsym.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "direct.h"
#include "fmi.h"
#include "forward.h"
#include "python_env.h"
#include "pythonfmu_contract.h"
#include "remote.h"

#define EXPORT __attribute__((visibility("default")))


/* A call made before a successful instantiation, or with no component: fmi2Error / fmi3Error. */
__attribute__((visibility("hidden"), used)) int hsi_refused(void) { return 3; }

/* One pointer per forwarded or wrapped function, pointing at pythonfmu's once it is loaded, and one
 * trampoline per forwarded function that puts pythonfmu's component (the first field of our record) in
 * place of the host's and jumps through the pointer, every other argument register and the stack untouched. */
#define POINTER(name) __attribute__((visibility("hidden"))) void *hsi_fwd_##name = (void *)hsi_refused;
FORWARDED(POINTER)
WRAPPED(POINTER)
#if defined(__x86_64__)
#define TRAMPOLINE(name) \
    __asm__(".text\n.globl " #name "\n.type " #name ",@function\n" #name ":\n" \
            "\ttest %rdi, %rdi\n\tjz hsi_refused\n\tmov (%rdi), %rdi\n" \
            "\tjmp *hsi_fwd_" #name "(%rip)\n.size " #name ",.-" #name "\n");
#else
/* The platform folders are x86_64's (binaries/linux64, x86_64-linux): elsewhere the build fails here, says so
 * once, and keeps pythonfmu's binary (Python hosts only; fmu_build/native.py). */
#error "the loader's trampolines are written for x86_64 only"
#endif
FORWARDED(TRAMPOLINE)

/* ---- loading pythonfmu's library ---------------------------------------------------------------- */

static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static void *pythonfmu;            /* pythonfmu's library, once loaded (and the pointers set) */
static int remote;                 /* out of process (remote.h): the pointers are remote_fmi<2|3>.c's */
static void (*pythonfmu_finalize)(void);

static void finalize(void)
{
    if (pythonfmu_finalize) pythonfmu_finalize();
}

/* pythonfmu's library, loaded once: 1 when it is and the forwarding pointers are set. */
static int load(void)
{
    pthread_mutex_lock(&lock);
    if (!pythonfmu && !remote && hsi_out_of_process()) { /* decided once, at the first instantiation */
        hsi_remote_bind();
        remote = 1;
    }
    /* Several FMUs' loaders may instantiate at once from several threads, and only one may start Python: the
     * lock of stderr is one lock that every library of the process shares (recursive, held only here). */
    flockfile(stderr);
    int ready = !remote && !pythonfmu && !hsi_failure[0] && hsi_ensure_python() && hsi_check_release(HSI_LIBRARY,
                                                                                          HSI_LIBRARY_RELEASE);
    funlockfile(stderr);
    if (!ready && !remote && !pythonfmu && hsi_host_python_unfit && hsi_out_of_process_allowed()) {
        char why[MESSAGE + 20];
        snprintf(why, sizeof why, "not in process: %s", hsi_failure);
        hsi_remote_because(why); /* the host's Python cannot run it: the recorded one can, in a worker */
        hsi_failure[0] = '\0';
        hsi_remote_bind();
        remote = 1;
    }
    if (ready) {
        char folder[PATHLEN], path[PATHLEN];
        Dl_info info;
        hsi_own_folder(folder, sizeof folder);
        dladdr((void *)load, &info);
        const char *name = strrchr(info.dli_fname, '/') + 1;
        snprintf(path, sizeof path, "%s/%.*s_pythonfmu.so", folder, (int)(strlen(name) - 3), name);
        void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
        if (!lib) {
            hsi_fail("cannot load pythonfmu's library: %s", dlerror());
        } else {
#define RESOLVE(name) { void *f = dlsym(lib, #name); if (f) hsi_fwd_##name = f; }
            FORWARDED(RESOLVE)
            WRAPPED(RESOLVE)
#undef RESOLVE
            pythonfmu_finalize = (void (*)(void))dlsym(lib, "finalizePythonInterpreter");
            atexit(finalize); /* registered after pythonfmu's static objects: runs before their destructors */
            pythonfmu = lib;
        }
    }
    int ok = remote || pythonfmu != NULL;
    pthread_mutex_unlock(&lock);
    return ok;
}

/* ---- the functions that exist before an instance does ------------------------------------------ */

/* Why this instantiation is refused, where it is: the load's failure, or what script_present found. */
static _Thread_local char refusal[MESSAGE];

/* pythonfmu reads the model's module name from resources/slavemodule.txt and runs resources/<module>.py; where
 * that script is missing its findClass returns no class with no Python exception set, and the host dies
 * (SIGSEGV); pythonfmu3 0.3.4 dies too where the script raises on import, so an FMI 3.0 build's loader imports
 * it first. 1 when it is there (and imports), else 0 with refusal naming what is missing or what it raised. */
static int script_present(void)
{
    char folder[PATHLEN], path[PATHLEN + 300], module[256] = "";
    if (!hsi_own_folder(folder, sizeof folder)) return 1;
    snprintf(path, sizeof path, "%s/../../resources/slavemodule.txt", folder);
    FILE *f = fopen(path, "r");
    if (f) {
        if (!fgets(module, sizeof module, f)) module[0] = '\0';
        fclose(f);
    }
    module[strcspn(module, "\r\n")] = '\0';
    if (module[0]) snprintf(path, sizeof path, "%s/../../resources/%s.py", folder, module);
    struct stat st;
    if (!module[0] || stat(path, &st) != 0 || !S_ISREG(st.st_mode)) {
        snprintf(refusal, sizeof refusal, "the FMU's resources are incomplete: %s is missing%s", path,
                 module[0] ? " (the model's script)" : " or empty");
        return 0;
    }
#if HSI_FMI_VERSION == 3
    char why[MESSAGE - 100];
    *strrchr(path, '/') = '\0'; /* the resources folder */
    if (!hsi_import_model(path, module, why, sizeof why)) {
        snprintf(refusal, sizeof refusal, "the model's script %s.py does not import: %s", module, why);
        return 0;
    }
#endif
    return 1;
}

/* pythonfmu's own instantiate function, once its library is loaded (else NULL, refusal says why). */
static void *instantiate_function(const char *name)
{
    if (!load()) {
        snprintf(refusal, sizeof refusal, "%s", hsi_failure);
        return NULL;
    }
    if (remote) { /* the worker checks the script */
        void *f = hsi_remote_function(name);
        if (!f) snprintf(refusal, sizeof refusal, "out of process: %s is not served (co-simulation only)", name);
        return f;
    }
    return script_present() ? dlsym(pythonfmu, name) : NULL;
}

/* A new record (remote: with no offer of direct access to take). */
static HsiInstance *record_of(void) { return hsi_begin(hsi_flush_log, remote); }

/* The record, the host's component, once the instance is made (or NULL); a remote one says which worker serves it. */
static void *finish(HsiInstance *record, void *component)
{
    HsiInstance *made = hsi_end(record, component);
    if (made && remote) made->path = hsi_remote_path(made->component);
    return made;
}

#if HSI_FMI_VERSION == 2
/* FMI: errors reach the host's logger whatever loggingOn says, but pythonfmu (FMI 2.0; pythonfmu3 logs them
 * anyway) says why it could not instantiate only with loggingOn true. So an FMI 2.0 instantiation that fails
 * with it false is asked again with it true and a logger of the loader's, which keeps the error lines; they
 * reach the host's logger as one line. */
typedef struct {
    char text[MESSAGE];
    size_t used;
} Captured;

static void keep(Captured *c, int status, const char *message)
{
    if (status < 3 /* Error, Fatal */ || !message) return;
    for (const char *p = message; *p && c->used + 3 < sizeof c->text; p++) {
        if (*p == '\n') {
            c->text[c->used++] = ';';
            c->text[c->used++] = ' ';
        } else {
            c->text[c->used++] = *p;
        }
    }
    if (c->used + 3 < sizeof c->text) {
        c->text[c->used++] = ';';
        c->text[c->used++] = ' ';
    }
    c->text[c->used] = '\0';
}

static void reason_of(Captured *c)
{
    while (c->used && (c->text[c->used - 1] == ' ' || c->text[c->used - 1] == ';')) c->text[--c->used] = '\0';
    snprintf(refusal, sizeof refusal, "%s", c->used ? c->text : "pythonfmu gave no instance and no reason");
}

typedef fmi2InstantiateTYPE *Fmi2Instantiate;

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

static void capture2(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                     fmi2String message, ...)
{
    (void)name;
    (void)category;
    char text[MESSAGE];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message, args);
    va_end(args);
    keep(env, status, text);
}

EXPORT fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                                     const fmi2CallbackFunctions *callbacks, fmi2Boolean visible, fmi2Boolean logging)
{
    Fmi2Instantiate forward = (Fmi2Instantiate)instantiate_function("fmi2Instantiate");
    if (forward) {
        HsiInstance *record = record_of();
        void *made = record ? finish(record, forward(name, type, guid, resources, callbacks, visible, logging)) : NULL;
        if (made && logging && callbacks && callbacks->logger) /* which path serves it, once (logAll) */
            callbacks->logger(callbacks->componentEnvironment, name, fmi2OK, "logAll",
                              ((HsiInstance *)made)->path);
        if (made || logging || !record || remote) return made; /* a worker says why itself */
        Captured captured = {.used = 0};
        fmi2CallbackFunctions mine = callbacks ? *callbacks : (fmi2CallbackFunctions){0};
        mine.logger = capture2;
        mine.componentEnvironment = &captured;
        record = record_of();
        made = record ? finish(record, forward(name, type, guid, resources, &mine, visible, 1)) : NULL;
        if (made) /* made this time, but with the loader's logger (of this call): freed, the failure reported */
            hsi_free(made, (void (*)(void *))hsi_fwd_fmi2FreeInstance);
        reason_of(&captured);
    }
    char text[2 * MESSAGE];
    size_t j = 0;
    for (const char *p = refusal; *p && j + 2 < sizeof text; p++) {
        text[j++] = *p;
        if (*p == '%') text[j++] = '%'; /* the FMI 2.0 logger reads its message as a format */
    }
    text[j] = '\0';
    if (callbacks && callbacks->logger)
        callbacks->logger(callbacks->componentEnvironment, name, fmi2Error, "logError", text);
    else
        fprintf(stderr, "%s: %s\n", name ? name : "FMU", refusal);
    return NULL;
}
#else
typedef fmi3LogMessageCallback Fmi3Log;
typedef fmi3InstantiateCoSimulationTYPE *Fmi3InstantiateCS;
typedef fmi3InstantiateModelExchangeTYPE *Fmi3InstantiateME;
typedef fmi3InstantiateScheduledExecutionTYPE *Fmi3InstantiateSE;

EXPORT const char *fmi3GetVersion(void) { return "3.0"; }

static fmi3Instance refuse(fmi3String name, fmi3InstanceEnvironment environment, Fmi3Log log)
{
    if (log) log(environment, fmi3Error, "logError", refusal);
    else fprintf(stderr, "%s: %s\n", name ? name : "FMU", refusal);
    return NULL;
}

/* An instance made (or NULL): where logging is on, which path serves it, once (logAll). */
static fmi3Instance made(fmi3Instance instance, fmi3Boolean logging, fmi3InstanceEnvironment environment, Fmi3Log log)
{
    if (instance && logging && log) log(environment, fmi3OK, "logAll", ((HsiInstance *)instance)->path);
    return instance;
}

EXPORT fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String resources,
                                                 fmi3Boolean visible, fmi3Boolean logging, fmi3Boolean event_mode,
                                                 fmi3Boolean early_return, const fmi3ValueReference required[],
                                                 size_t nrequired, fmi3InstanceEnvironment environment, Fmi3Log log,
                                                 fmi3IntermediateUpdateCallback intermediate)
{
    Fmi3InstantiateCS forward = (Fmi3InstantiateCS)instantiate_function("fmi3InstantiateCoSimulation");
    HsiInstance *record = forward ? record_of() : NULL;
    if (!record) return refuse(name, environment, log);
    return made(finish(record, forward(name, token, resources, visible, logging, event_mode, early_return, required,
                                        nrequired, environment, log, intermediate)),
                logging, environment, log);
}

EXPORT fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token, fmi3String resources,
                                                  fmi3Boolean visible, fmi3Boolean logging,
                                                  fmi3InstanceEnvironment environment, Fmi3Log log)
{
    Fmi3InstantiateME forward = (Fmi3InstantiateME)instantiate_function("fmi3InstantiateModelExchange");
    HsiInstance *record = forward ? record_of() : NULL;
    if (!record) return refuse(name, environment, log);
    return made(finish(record, forward(name, token, resources, visible, logging, environment, log)), logging,
                environment, log);
}

EXPORT fmi3Instance fmi3InstantiateScheduledExecution(fmi3String name, fmi3String token, fmi3String resources,
                                                       fmi3Boolean visible, fmi3Boolean logging,
                                                       fmi3InstanceEnvironment environment, Fmi3Log log,
                                                       fmi3ClockUpdateCallback clock_update,
                                                       fmi3LockPreemptionCallback lock_preemption,
                                                       fmi3UnlockPreemptionCallback unlock_preemption)
{
    Fmi3InstantiateSE forward = (Fmi3InstantiateSE)instantiate_function("fmi3InstantiateScheduledExecution");
    HsiInstance *record = forward ? record_of() : NULL;
    if (!record) return refuse(name, environment, log);
    return made(finish(record, forward(name, token, resources, visible, logging, environment, log, clock_update,
                                        lock_preemption, unlock_preemption)),
                logging, environment, log);
}
#endif
