/* hsi-cosim's FMU loader: the binary a host loads as binaries/<platform>/<modelIdentifier>.so.
 *
 * pythonfmu's export library (beside this one, as <modelIdentifier>_pythonfmu.so) calls into a Python
 * interpreter it does not link: in a Python host (FMPy, libcosimpy, ecospy) that is the host's, and in a
 * native host there is none, so the host's dlopen fails on its first Py symbol. This library has no Python
 * symbols. At the first instantiation it finds the host's interpreter, or starts one on the Python
 * environment the FMU was built from (resources/python_environment.txt, written by fmu_build), or on the one
 * that HSI_COSIM_PYTHON names; then it loads pythonfmu's library and forwards every FMI function to it.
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
 * Compiled by fmu_build with -DHSI_FMI_VERSION=2 or 3 against the building Python's headers (for PyConfig),
 * without linking libpython: every Python function is looked up with dlsym.
 */
#define _GNU_SOURCE
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <dirent.h>
#include <dlfcn.h>
#include <errno.h>
#include <link.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "direct.h"

#define EXPORT __attribute__((visibility("default")))
#define MESSAGE 1024
#define PATHLEN 4096

/* The FMI functions forwarded unchanged (the component the host passes is our record: the trampolines load
 * pythonfmu's from it); WRAPPED are written out in direct.c, the instantiate and version functions below. */
#if HSI_FMI_VERSION == 2
#define FORWARDED(X) \
    X(fmi2SetDebugLogging) X(fmi2SetupExperiment) X(fmi2EnterInitializationMode) \
    X(fmi2ExitInitializationMode) X(fmi2Terminate) X(fmi2GetInteger) \
    X(fmi2GetBoolean) X(fmi2GetString) X(fmi2SetInteger) X(fmi2SetBoolean) X(fmi2SetString) \
    X(fmi2GetFMUstate) X(fmi2SetFMUstate) X(fmi2FreeFMUstate) X(fmi2SerializedFMUstateSize) \
    X(fmi2SerializeFMUstate) X(fmi2DeSerializeFMUstate) X(fmi2GetDirectionalDerivative) \
    X(fmi2SetRealInputDerivatives) X(fmi2GetRealOutputDerivatives) X(fmi2CancelStep) \
    X(fmi2GetStatus) X(fmi2GetIntegerStatus) X(fmi2GetStringStatus)
#define WRAPPED(X) \
    X(fmi2FreeInstance) X(fmi2Reset) X(fmi2GetReal) X(fmi2SetReal) X(fmi2DoStep) X(fmi2GetRealStatus) \
    X(fmi2GetBooleanStatus)
#elif HSI_FMI_VERSION == 3
#define FORWARDED(X) \
    X(fmi3ActivateModelPartition) X(fmi3CompletedIntegratorStep) X(fmi3DeserializeFMUState) \
    X(fmi3EnterConfigurationMode) X(fmi3EnterContinuousTimeMode) X(fmi3EnterEventMode) \
    X(fmi3EnterInitializationMode) X(fmi3EnterStepMode) X(fmi3EvaluateDiscreteStates) \
    X(fmi3ExitConfigurationMode) X(fmi3ExitInitializationMode) X(fmi3FreeFMUState) \
    X(fmi3GetAdjointDerivative) X(fmi3GetBinary) X(fmi3GetBoolean) X(fmi3GetClock) \
    X(fmi3GetContinuousStateDerivatives) X(fmi3GetContinuousStates) X(fmi3GetDirectionalDerivative) \
    X(fmi3GetEventIndicators) X(fmi3GetFMUState) X(fmi3GetFloat32) X(fmi3GetInt16) \
    X(fmi3GetInt32) X(fmi3GetInt64) X(fmi3GetInt8) X(fmi3GetIntervalDecimal) X(fmi3GetIntervalFraction) \
    X(fmi3GetNominalsOfContinuousStates) X(fmi3GetNumberOfContinuousStates) \
    X(fmi3GetNumberOfEventIndicators) X(fmi3GetNumberOfVariableDependencies) X(fmi3GetOutputDerivatives) \
    X(fmi3GetShiftDecimal) X(fmi3GetShiftFraction) X(fmi3GetString) X(fmi3GetUInt16) X(fmi3GetUInt32) \
    X(fmi3GetUInt64) X(fmi3GetUInt8) X(fmi3GetVariableDependencies) X(fmi3SerializeFMUState) \
    X(fmi3SerializedFMUStateSize) X(fmi3SetBinary) X(fmi3SetBoolean) X(fmi3SetClock) \
    X(fmi3SetContinuousStates) X(fmi3SetDebugLogging) X(fmi3SetFMUState) X(fmi3SetFloat32) \
    X(fmi3SetInt16) X(fmi3SetInt32) X(fmi3SetInt64) X(fmi3SetInt8) \
    X(fmi3SetIntervalDecimal) X(fmi3SetIntervalFraction) X(fmi3SetShiftDecimal) X(fmi3SetShiftFraction) \
    X(fmi3SetString) X(fmi3SetTime) X(fmi3SetUInt16) X(fmi3SetUInt32) X(fmi3SetUInt64) X(fmi3SetUInt8) \
    X(fmi3Terminate) X(fmi3UpdateDiscreteStates)
#define WRAPPED(X) X(fmi3FreeInstance) X(fmi3Reset) X(fmi3GetFloat64) X(fmi3SetFloat64) X(fmi3DoStep)
#else
#error HSI_FMI_VERSION must be 2 or 3
#endif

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
#elif defined(__aarch64__)
#define TRAMPOLINE(name) \
    __asm__(".text\n.globl " #name "\n.type " #name ",%function\n" #name ":\n" \
            "\tcbz x0, hsi_refused\n\tldr x0, [x0]\n" \
            "\tadrp x16, hsi_fwd_" #name "\n\tldr x16, [x16, :lo12:hsi_fwd_" #name "]\n\tbr x16\n" \
            ".size " #name ",.-" #name "\n");
#else
#error "trampolines are written for x86_64 and aarch64 only"
#endif
FORWARDED(TRAMPOLINE)

/* ---- the Python environment ------------------------------------------------------------------------ */

typedef struct {
    char version[16];      /* "3.11" */
    char executable[PATHLEN]; /* its python, from which Python finds its prefix and a venv's site-packages */
    char libpython[PATHLEN];
    char sites[8][PATHLEN];   /* site-packages folders added with site.addsitedir */
    int nsites;
    char requires[512];    /* comma-separated modules the FMU imports */
    char origin[PATHLEN];     /* where the environment came from, for messages */
} Environment;

static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static void *pythonfmu;            /* pythonfmu's library, once loaded (and the pointers set) */
static char failure[MESSAGE];      /* why loading failed, repeated at every later instantiation */
static void (*pythonfmu_finalize)(void);

static void fail(const char *format, ...) __attribute__((format(printf, 1, 2)));
static void fail(const char *format, ...)
{
    va_list args;
    va_start(args, format);
    vsnprintf(failure, sizeof failure, format, args);
    va_end(args);
    for (char *p = failure; *p; p++)
        if (*p == '\n' || *p == '\r') *p = ' '; /* one line */
}

static int is_file(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

static int is_dir(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0 && S_ISDIR(st.st_mode);
}

/* This library's folder (binaries/<platform>), found from the address of one of its functions. */
static int own_folder(char *out, size_t size)
{
    Dl_info info;
    if (!dladdr((void *)own_folder, &info) || !info.dli_fname) return 0;
    snprintf(out, size, "%s", info.dli_fname);
    char *slash = strrchr(out, '/');
    if (!slash) return 0;
    *slash = '\0';
    return 1;
}

static void trim(char *s)
{
    size_t n = strlen(s);
    while (n && (s[n - 1] == '\n' || s[n - 1] == '\r' || s[n - 1] == ' ')) s[--n] = '\0';
}

/* resources/python_environment.txt: key=value lines ("site" may repeat), written at build time. */
static int read_record(const char *path, Environment *env)
{
    FILE *f = fopen(path, "r");
    if (!f) {
        fail("cannot read %s (%s): the FMU's resources are incomplete", path, strerror(errno));
        return 0;
    }
    char line[PATHLEN];
    while (fgets(line, sizeof line, f)) {
        trim(line);
        char *value = strchr(line, '=');
        if (line[0] == '#' || !value) continue;
        *value++ = '\0';
        if (!strcmp(line, "version")) snprintf(env->version, sizeof env->version, "%s", value);
        else if (!strcmp(line, "executable")) snprintf(env->executable, sizeof env->executable, "%s", value);
        else if (!strcmp(line, "libpython")) snprintf(env->libpython, sizeof env->libpython, "%s", value);
        else if (!strcmp(line, "requires")) snprintf(env->requires, sizeof env->requires, "%s", value);
        else if (!strcmp(line, "site") && env->nsites < 8)
            snprintf(env->sites[env->nsites++], sizeof env->sites[0], "%s", value);
    }
    fclose(f);
    if (!env->version[0]) {
        fail("%s names no Python version", path);
        return 0;
    }
    return 1;
}

/* HSI_COSIM_PYTHON: a Python environment's folder (a venv, or an installation prefix such as /usr). */
static int from_variable(const char *root, Environment *env)
{
    char path[PATHLEN];
    snprintf(env->origin, sizeof env->origin, "HSI_COSIM_PYTHON=%s", root);
    env->nsites = 0; /* the build machine's folders mean nothing here; site finds the environment's own */
    snprintf(path, sizeof path, "%s/lib/python%s", root, env->version);
    if (!is_dir(path)) {
        char found[64] = "no Python";
        snprintf(path, sizeof path, "%s/lib", root);
        DIR *lib = opendir(path);
        for (struct dirent *e; lib && (e = readdir(lib));)
            if (!strncmp(e->d_name, "python3.", 8)) snprintf(found, sizeof found, "Python %s", e->d_name + 6);
        if (lib) closedir(lib);
        fail("%s holds %s; this FMU needs a Python %s environment's folder", env->origin, found, env->version);
        return 0;
    }
    const char *names[] = {"python%s", "python3", "python"};
    env->executable[0] = '\0';
    for (int i = 0; i < 3 && !env->executable[0]; i++) {
        char name[32];
        snprintf(name, sizeof name, names[i], env->version);
        snprintf(path, sizeof path, "%s/bin/%s", root, name);
        if (is_file(path)) snprintf(env->executable, sizeof env->executable, "%s", path);
    }
    if (!env->executable[0]) {
        fail("%s has no bin/python3", env->origin);
        return 0;
    }
    /* libpython lives with the base installation: a venv names it in pyvenv.cfg ("home = <base>/bin"). */
    char base[PATHLEN];
    snprintf(base, sizeof base, "%s", root);
    snprintf(path, sizeof path, "%s/pyvenv.cfg", root);
    FILE *f = fopen(path, "r");
    if (f) {
        char line[PATHLEN];
        while (fgets(line, sizeof line, f)) {
            trim(line);
            if (strncmp(line, "home", 4)) continue;
            char *value = strchr(line, '=');
            if (!value) continue;
            for (value++; *value == ' '; value++) {}
            snprintf(base, sizeof base, "%s", value);
            char *slash = strrchr(base, '/');
            if (slash && !strcmp(slash, "/bin")) *slash = '\0';
        }
        fclose(f);
    }
#if defined(__x86_64__)
    const char *multiarch = "x86_64-linux-gnu";
#else
    const char *multiarch = "aarch64-linux-gnu";
#endif
    const char *patterns[] = {"%s/lib/libpython%s.so.1.0", "%s/lib/libpython%s.so", "%s/lib/%s/libpython%s.so.1.0"};
    env->libpython[0] = '\0';
    for (int i = 0; i < 3 && !env->libpython[0]; i++) {
        if (i < 2) snprintf(path, sizeof path, patterns[i], base, env->version);
        else snprintf(path, sizeof path, patterns[i], base, multiarch, env->version);
        if (is_file(path)) snprintf(env->libpython, sizeof env->libpython, "%s", path);
    }
    if (!env->libpython[0]) /* the system's, by its soname */
        snprintf(env->libpython, sizeof env->libpython, "libpython%s.so.1.0", env->version);
    return 1;
}

/* The environment to start: the one recorded at build time, or HSI_COSIM_PYTHON's. */
static int find_environment(Environment *env)
{
    char folder[PATHLEN], path[PATHLEN];
    if (!own_folder(folder, sizeof folder)) {
        fail("cannot find the FMU's own folder");
        return 0;
    }
    snprintf(path, sizeof path, "%s/../../resources/python_environment.txt", folder);
    if (!read_record(path, env)) return 0;
    const char *variable = getenv("HSI_COSIM_PYTHON");
    if (variable && *variable) return from_variable(variable, env);
    snprintf(env->origin, sizeof env->origin, "the Python environment the FMU was built from (%s)", env->executable);
    if (!is_file(env->executable)) {
        fail("%s is gone: set HSI_COSIM_PYTHON to a Python %s environment that has %s", env->origin,
             env->version, env->requires);
        return 0;
    }
    return 1;
}

/* ---- the interpreter ----------------------------------------------------------------------------- */

typedef struct {
    void *lib;
    __typeof__(Py_IsInitialized) *IsInitialized;
    __typeof__(Py_GetVersion) *GetVersion;
    __typeof__(PyConfig_InitIsolatedConfig) *InitIsolatedConfig;
    __typeof__(PyConfig_SetBytesString) *SetBytesString;
    __typeof__(PyConfig_Clear) *Clear;
    __typeof__(Py_InitializeFromConfig) *InitializeFromConfig;
    __typeof__(PyStatus_Exception) *Exception;
    __typeof__(PyEval_SaveThread) *SaveThread;
    __typeof__(PyImport_ImportModule) *ImportModule;
    __typeof__(PyObject_CallMethod) *CallMethod;
    __typeof__(PyErr_Fetch) *ErrFetch;
    __typeof__(PyObject_Str) *Str;
    __typeof__(PyUnicode_AsUTF8) *AsUTF8;
    __typeof__(Py_DecRef) *DecRef;
} Python;

static int bind(Python *py)
{
#define BIND(field, name) if (!(py->field = (__typeof__(py->field))dlsym(py->lib, #name))) return 0;
    BIND(IsInitialized, Py_IsInitialized) BIND(GetVersion, Py_GetVersion)
    BIND(InitIsolatedConfig, PyConfig_InitIsolatedConfig) BIND(SetBytesString, PyConfig_SetBytesString)
    BIND(Clear, PyConfig_Clear) BIND(InitializeFromConfig, Py_InitializeFromConfig)
    BIND(Exception, PyStatus_Exception) BIND(SaveThread, PyEval_SaveThread)
    BIND(ImportModule, PyImport_ImportModule) BIND(CallMethod, PyObject_CallMethod) BIND(ErrFetch, PyErr_Fetch)
    BIND(Str, PyObject_Str) BIND(AsUTF8, PyUnicode_AsUTF8) BIND(DecRef, Py_DecRef)
#undef BIND
    return 1;
}

/* The text of the pending Python exception (cleared). */
static const char *exception_text(Python *py, char *out, size_t size)
{
    PyObject *type, *value, *traceback;
    py->ErrFetch(&type, &value, &traceback);
    PyObject *text = value ? py->Str(value) : NULL;
    const char *utf8 = text ? py->AsUTF8(text) : NULL;
    snprintf(out, size, "%s", utf8 ? utf8 : "unknown error");
    if (text) py->DecRef(text);
    if (type) py->DecRef(type);
    if (value) py->DecRef(value);
    if (traceback) py->DecRef(traceback);
    return out;
}

/* With the GIL held: the recorded site folders added, and every required module importable. */
static int prepare(Python *py, Environment *env)
{
    char text[512];
    PyObject *site = py->ImportModule("site");
    if (!site) {
        fail("%s: cannot import site (%s)", env->origin, exception_text(py, text, sizeof text));
        return 0;
    }
    for (int i = 0; i < env->nsites; i++) {
        PyObject *done = is_dir(env->sites[i]) ? py->CallMethod(site, "addsitedir", "s", env->sites[i]) : NULL;
        if (done) py->DecRef(done);
        else if (is_dir(env->sites[i])) exception_text(py, text, sizeof text);
    }
    py->DecRef(site);
    char modules[512];
    snprintf(modules, sizeof modules, "%s", env->requires);
    for (char *save = NULL, *name = strtok_r(modules, ",", &save); name; name = strtok_r(NULL, ",", &save)) {
        PyObject *module = py->ImportModule(name);
        if (!module) {
            fail("%s cannot import %s (%s); set HSI_COSIM_PYTHON to a Python %s environment that has %s",
                 env->origin, name, exception_text(py, text, sizeof text), env->version, env->requires);
            return 0;
        }
        py->DecRef(module);
    }
    return 1;
}

/* Start Python on the environment: isolated from the host's PYTHON* variables, no signal handlers. */
static int start(Python *py, Environment *env)
{
    PyConfig config;
    py->InitIsolatedConfig(&config);
    config.install_signal_handlers = 0; /* the host owns SIGINT */
    PyStatus status = py->SetBytesString(&config, &config.program_name, env->executable);
    if (!py->Exception(status)) status = py->InitializeFromConfig(&config);
    py->Clear(&config);
    if (py->Exception(status)) {
        fail("%s did not start: %s", env->origin, status.err_msg ? status.err_msg : "unknown error");
        return 0;
    }
    int ready = prepare(py, env);
    py->SaveThread(); /* pythonfmu takes the GIL in every call, from any thread */
    return ready;
}

/* A libpython already in the process, loaded locally by its host (its path, to make it global). */
static int find_loaded(struct dl_phdr_info *info, size_t size, void *out)
{
    (void)size;
    const char *slash = strrchr(info->dlpi_name, '/');
    const char *name = slash ? slash + 1 : info->dlpi_name;
    if (strncmp(name, "libpython3", 10)) return 0;
    snprintf(out, PATHLEN, "%s", info->dlpi_name);
    return 1;
}

static int running(Python *py)
{
    return py->lib && bind(py) && py->IsInitialized();
}

/* A Python interpreter for pythonfmu: the host's, or one started here. */
static int ensure_python(void)
{
    Python py = {RTLD_DEFAULT};
    if (running(&py)) return 1; /* a Python host, or an FMU loaded before this one */
    char loaded[PATHLEN] = "";
    dl_iterate_phdr(find_loaded, loaded); /* dlopen only after the iteration, which holds the loader's lock */
    py.lib = loaded[0] ? dlopen(loaded, RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD) : NULL;
    if (running(&py)) return 1;
    Environment env = {0};
    if (!find_environment(&env)) return 0;
    py.lib = dlopen(env.libpython, RTLD_NOW | RTLD_GLOBAL);
    if (!py.lib) {
        fail("%s: cannot load libpython%s (%s); set HSI_COSIM_PYTHON to a Python %s environment", env.origin,
             env.version, dlerror(), env.version);
        return 0;
    }
    if (!bind(&py)) {
        fail("%s: %s lacks the Python C API", env.origin, env.libpython);
        return 0;
    }
    char prefix[20];
    snprintf(prefix, sizeof prefix, "%s.", env.version);
    if (strncmp(py.GetVersion(), prefix, strlen(prefix))) {
        fail("%s is Python %.*s; this FMU needs Python %s", env.origin, 5, py.GetVersion(), env.version);
        return 0;
    }
    return py.IsInitialized() || start(&py, &env);
}

static void finish(void)
{
    if (pythonfmu_finalize) pythonfmu_finalize();
}

/* pythonfmu's library, loaded once: 1 when it is and the forwarding pointers are set. */
static int load(void)
{
    pthread_mutex_lock(&lock);
    /* Several FMUs' loaders may instantiate at once from several threads, and only one may start Python: the
     * lock of stderr is one lock that every library of the process shares (recursive, held only here). */
    flockfile(stderr);
    int ready = !pythonfmu && !failure[0] && ensure_python();
    funlockfile(stderr);
    if (ready) {
        char folder[PATHLEN], path[PATHLEN];
        Dl_info info;
        own_folder(folder, sizeof folder);
        dladdr((void *)load, &info);
        const char *name = strrchr(info.dli_fname, '/') + 1;
        snprintf(path, sizeof path, "%s/%.*s_pythonfmu.so", folder, (int)(strlen(name) - 3), name);
        void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
        if (!lib) {
            fail("cannot load pythonfmu's library: %s", dlerror());
        } else {
#define RESOLVE(name) { void *f = dlsym(lib, #name); if (f) hsi_fwd_##name = f; }
            FORWARDED(RESOLVE)
            WRAPPED(RESOLVE)
#undef RESOLVE
            pythonfmu_finalize = (void (*)(void))dlsym(lib, "finalizePythonInterpreter");
            atexit(finish); /* registered after pythonfmu's static objects: runs before their destructors */
            pythonfmu = lib;
        }
    }
    int ok = pythonfmu != NULL;
    pthread_mutex_unlock(&lock);
    return ok;
}

/* ---- the functions that exist before an instance does ------------------------------------------ */

/* pythonfmu's own instantiate function, once its library is loaded (else NULL, failure says why). */
static void *instantiate_function(const char *name)
{
    return load() ? dlsym(pythonfmu, name) : NULL;
}

#if HSI_FMI_VERSION == 2
typedef void (*Fmi2Logger)(void *, const char *, int, const char *, const char *, ...);
typedef struct {
    Fmi2Logger logger;
    void *allocateMemory, *freeMemory, *stepFinished;
    void *componentEnvironment;
} Fmi2Callbacks;
typedef void *(*Fmi2Instantiate)(const char *, int, const char *, const char *, const Fmi2Callbacks *, int, int);

EXPORT const char *fmi2GetTypesPlatform(void) { return "default"; }
EXPORT const char *fmi2GetVersion(void) { return "2.0"; }

EXPORT void *fmi2Instantiate(const char *name, int type, const char *guid, const char *resources,
                             const Fmi2Callbacks *callbacks, int visible, int logging)
{
    Fmi2Instantiate forward = (Fmi2Instantiate)instantiate_function("fmi2Instantiate");
    if (forward) {
        HsiInstance *in = hsi_begin();
        return in ? hsi_end(in, forward(name, type, guid, resources, callbacks, visible, logging)) : NULL;
    }
    char text[2 * MESSAGE];
    size_t j = 0;
    for (const char *p = failure; *p && j + 2 < sizeof text; p++) {
        text[j++] = *p;
        if (*p == '%') text[j++] = '%'; /* the FMI 2.0 logger reads its message as a format */
    }
    text[j] = '\0';
    if (callbacks && callbacks->logger)
        callbacks->logger(callbacks->componentEnvironment, name, 3 /* fmi2Error */, "logError", text);
    else
        fprintf(stderr, "%s: %s\n", name ? name : "FMU", failure);
    return NULL;
}
#else
typedef void (*Fmi3Log)(void *, int, const char *, const char *);
typedef void *(*Fmi3InstantiateCS)(const char *, const char *, const char *, int, int, int, int, const unsigned *,
                                   size_t, void *, Fmi3Log, void *);
typedef void *(*Fmi3InstantiateME)(const char *, const char *, const char *, int, int, void *, Fmi3Log);
typedef void *(*Fmi3InstantiateSE)(const char *, const char *, const char *, int, int, void *, Fmi3Log, void *,
                                   void *, void *);

EXPORT const char *fmi3GetVersion(void) { return "3.0"; }

static void *refuse(const char *name, void *environment, Fmi3Log log)
{
    if (log) log(environment, 3 /* fmi3Error */, "logError", failure);
    else fprintf(stderr, "%s: %s\n", name ? name : "FMU", failure);
    return NULL;
}

EXPORT void *fmi3InstantiateCoSimulation(const char *name, const char *token, const char *resources, int visible,
                                         int logging, int event_mode, int early_return, const unsigned *required,
                                         size_t nrequired, void *environment, Fmi3Log log, void *intermediate)
{
    Fmi3InstantiateCS forward = (Fmi3InstantiateCS)instantiate_function("fmi3InstantiateCoSimulation");
    HsiInstance *in = forward ? hsi_begin() : NULL;
    return in ? hsi_end(in, forward(name, token, resources, visible, logging, event_mode, early_return, required,
                                    nrequired, environment, log, intermediate))
              : refuse(name, environment, log);
}

EXPORT void *fmi3InstantiateModelExchange(const char *name, const char *token, const char *resources, int visible,
                                          int logging, void *environment, Fmi3Log log)
{
    Fmi3InstantiateME forward = (Fmi3InstantiateME)instantiate_function("fmi3InstantiateModelExchange");
    HsiInstance *in = forward ? hsi_begin() : NULL;
    return in ? hsi_end(in, forward(name, token, resources, visible, logging, environment, log))
              : refuse(name, environment, log);
}

EXPORT void *fmi3InstantiateScheduledExecution(const char *name, const char *token, const char *resources,
                                               int visible, int logging, void *environment, Fmi3Log log,
                                               void *clock_update, void *lock_preemption, void *unlock_preemption)
{
    Fmi3InstantiateSE forward = (Fmi3InstantiateSE)instantiate_function("fmi3InstantiateScheduledExecution");
    HsiInstance *in = forward ? hsi_begin() : NULL;
    return in ? hsi_end(in, forward(name, token, resources, visible, logging, environment, log, clock_update,
                                    lock_preemption, unlock_preemption))
              : refuse(name, environment, log);
}
#endif
