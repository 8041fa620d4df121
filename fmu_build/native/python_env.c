/* The Python interpreter the loader's FMU runs in: the host's, or one started on the environment the FMU was
 * built from (resources/python_environment.txt) or on the one that HSI_COSIM_PYTHON names (loader.c; docs/fmus.md,
 * "Native hosts"). Every Python function is looked up with dlsym.
 */
#define _GNU_SOURCE
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <dlfcn.h>
#include <link.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "python_env.h"
#include "python_record.h"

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
    __typeof__(PyObject_GetAttrString) *GetAttrString;
    __typeof__(PyErr_Fetch) *ErrFetch;
    __typeof__(PyObject_Str) *Str;
    __typeof__(PyUnicode_AsUTF8) *AsUTF8;
    __typeof__(Py_DecRef) *DecRef;
    __typeof__(PyGILState_Ensure) *GILStateEnsure;
    __typeof__(PyGILState_Release) *GILStateRelease;
    __typeof__(PyOS_BeforeFork) *BeforeFork;
    __typeof__(PyOS_AfterFork_Parent) *AfterForkParent;
    __typeof__(PyOS_AfterFork_Child) *AfterForkChild;
} Python;

static int bind(Python *py)
{
#define BIND(field, name) if (!(py->field = (__typeof__(py->field))dlsym(py->lib, #name))) return 0;
    BIND(IsInitialized, Py_IsInitialized) BIND(GetVersion, Py_GetVersion)
    BIND(InitIsolatedConfig, PyConfig_InitIsolatedConfig) BIND(SetBytesString, PyConfig_SetBytesString)
    BIND(Clear, PyConfig_Clear) BIND(InitializeFromConfig, Py_InitializeFromConfig)
    BIND(Exception, PyStatus_Exception) BIND(SaveThread, PyEval_SaveThread)
    BIND(ImportModule, PyImport_ImportModule) BIND(CallMethod, PyObject_CallMethod) BIND(ErrFetch, PyErr_Fetch)
    BIND(GetAttrString, PyObject_GetAttrString)
    BIND(Str, PyObject_Str) BIND(AsUTF8, PyUnicode_AsUTF8) BIND(DecRef, Py_DecRef)
    BIND(GILStateEnsure, PyGILState_Ensure) BIND(GILStateRelease, PyGILState_Release)
    BIND(BeforeFork, PyOS_BeforeFork) BIND(AfterForkParent, PyOS_AfterFork_Parent)
    BIND(AfterForkChild, PyOS_AfterFork_Child)
#undef BIND
    return 1;
}

static Python running; /* the functions of the interpreter in use (the host's or the one started here) */
static int hosts; /* running is the host's own interpreter */
int hsi_host_python_unfit;

/* The pending Python exception as "Type: text" (cleared). */
static const char *exception_text(Python *py, char *out, size_t size)
{
    PyObject *type, *value, *traceback;
    py->ErrFetch(&type, &value, &traceback);
    PyObject *text = value ? py->Str(value) : NULL;
    PyObject *kind = type ? py->GetAttrString(type, "__name__") : NULL;
    const char *utf8 = text ? py->AsUTF8(text) : NULL, *name = kind ? py->AsUTF8(kind) : NULL;
    snprintf(out, size, "%s%s%s", name ? name : "", name ? ": " : "", utf8 ? utf8 : "unknown error");
    if (kind) py->DecRef(kind);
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
        hsi_fail("%s: cannot import site (%s)", env->origin, exception_text(py, text, sizeof text));
        return 0;
    }
    for (int i = 0; i < env->nsites; i++) {
        PyObject *done = hsi_is_dir(env->sites[i]) ? py->CallMethod(site, "addsitedir", "s", env->sites[i]) : NULL;
        if (done) py->DecRef(done);
        else if (hsi_is_dir(env->sites[i])) exception_text(py, text, sizeof text);
    }
    py->DecRef(site);
    char modules[512];
    snprintf(modules, sizeof modules, "%s", env->requires);
    for (char *save = NULL, *name = strtok_r(modules, ",", &save); name; name = strtok_r(NULL, ",", &save)) {
        PyObject *module = py->ImportModule(name);
        if (!module) {
            hsi_fail("%s cannot import %s (%s); set HSI_COSIM_PYTHON to a Python %s environment that has %s",
                 env->origin, name, exception_text(py, text, sizeof text), env->version, env->requires);
            return 0;
        }
        py->DecRef(module);
    }
    return 1;
}

/* ---- fork ------------------------------------------------------------------------------------------ */

/* A native host's fork() while another of its threads is inside an FMU would leave the child a GIL held by a
 * thread the child does not have: its next FMI call waits forever. For the interpreter started here (a Python
 * host forks through os.fork, which does the same itself), the host's fork takes the GIL first and does what
 * os.fork does around it: the child gets the interpreter in a consistent state, its other threads gone. */
static PyGILState_STATE fork_gil;

static void before_fork(void)
{
    if (!running.IsInitialized()) return; /* finalized at exit */
    fork_gil = running.GILStateEnsure(); /* waits for another thread's Python call to yield */
    running.BeforeFork();
}

static void after_fork_parent(void)
{
    if (!running.IsInitialized()) return;
    running.AfterForkParent();
    running.GILStateRelease(fork_gil);
}

static void after_fork_child(void)
{
    if (!running.IsInitialized()) return;
    running.AfterForkChild(); /* a new GIL, held by this thread, the only one */
    /* The GIL released but this thread's state kept: the others are gone, and Python 3.11 aborts on a new
     * thread state made where none is left ("init_threadstate: thread state already initialized"). */
    running.SaveThread();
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
        hsi_fail("%s did not start: %s", env->origin, status.err_msg ? status.err_msg : "unknown error");
        return 0;
    }
    int ready = prepare(py, env);
    py->SaveThread(); /* pythonfmu takes the GIL in every call, from any thread */
    pthread_atfork(before_fork, after_fork_parent, after_fork_child); /* (running is py) */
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

/* Whether py's library runs the FMU's Python version (the major.minor the build recorded). */
static int same_version(Python *py, const Environment *env)
{
    char prefix[20];
    snprintf(prefix, sizeof prefix, "%s.", env->version);
    return !strncmp(py->GetVersion(), prefix, strlen(prefix));
}

/* py's version as "3.12.1" (Py_GetVersion's text up to its first space). */
static const char *version_of(Python *py, char *out, size_t size)
{
    snprintf(out, size, "%s", py->GetVersion());
    out[strcspn(out, " ")] = '\0';
    return out;
}

/* The library that defines the C API in py (its path, for messages). */
static const char *library_of(Python *py)
{
    Dl_info info;
    return dladdr((void *)py->GetVersion, &info) && info.dli_fname ? info.dli_fname : "a libpython";
}

/* A Python whose C API is in the process's global scope (a Python host, an FMU loaded before this one, or a
 * host that loaded a libpython RTLD_GLOBAL): pythonfmu's library and numpy bind to it, whatever else is loaded,
 * so it must be running and of the FMU's version; anything else is refused with one line, never crashed into. */
static int global_usable(Python *py, const Environment *env)
{
    char version[32];
    if (!py->IsInitialized()) {
        hsi_fail("the host holds %s (Python %s) in its global symbol scope, not started: this FMU's Python %s "
                 "cannot run beside it (load it RTLD_LOCAL, or start it first)", library_of(py),
                 version_of(py, version, sizeof version), env->version);
        return 0;
    }
    if (!same_version(py, env)) {
        hsi_fail("the host runs Python %s (%s); this FMU was built for Python %s: build it with the host's "
                 "Python, or use a host without one", version_of(py, version, sizeof version), library_of(py),
                 env->version);
        return 0;
    }
    return 1;
}

/* A Python interpreter for pythonfmu: the host's, or one started here. */
int hsi_ensure_python(void)
{
    Environment env = {0};
    if (!hsi_read_own_record(&env)) return 0;
    Python py = {RTLD_DEFAULT};
    if (bind(&py)) {
        hsi_host_python_unfit = !global_usable(&py, &env);
        return !hsi_host_python_unfit && (running = py, hosts = 1);
    }
    char loaded[PATHLEN] = "";
    dl_iterate_phdr(find_loaded, loaded); /* dlopen only after the iteration, which holds the loader's lock */
    py.lib = loaded[0] ? dlopen(loaded, RTLD_NOW | RTLD_LOCAL | RTLD_NOLOAD) : NULL;
    if (py.lib && bind(&py) && py.IsInitialized() && same_version(&py, &env)) /* a host's own, local and running */
        return dlopen(loaded, RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD) != NULL && (running = py, hosts = 1);
    if (py.lib) dlclose(py.lib); /* any other local libpython stays the host's, out of the global scope: */
    if (!hsi_find_environment(&env)) return 0; /* ours loads beside it, isolated */
    py.lib = dlopen(env.libpython, RTLD_NOW | RTLD_GLOBAL);
    if (!py.lib) {
        hsi_fail("%s: cannot load libpython%s (%s); set HSI_COSIM_PYTHON to a Python %s environment", env.origin,
             env.version, dlerror(), env.version);
        return 0;
    }
    if (!bind(&py)) {
        hsi_fail("%s: %s lacks the Python C API", env.origin, env.libpython);
        return 0;
    }
    if (!same_version(&py, &env)) {
        char version[32];
        hsi_fail("%s is Python %s; this FMU needs Python %s", env.origin, version_of(&py, version, sizeof version),
                 env.version);
        return 0;
    }
    running = py;
    return py.IsInitialized() || start(&py, &env);
}

/* Import the model's module from the resources folder (kept in sys.modules, sys.path as it was), with the GIL
 * taken here: 1 when it imports, else 0 with why "Type: text". */
int hsi_import_model(const char *folder, const char *module, char *why, size_t size)
{
    Python *py = &running;
    PyGILState_STATE gil = py->GILStateEnsure();
    int imports = 0;
    PyObject *sys = py->ImportModule("sys"), *path = sys ? py->GetAttrString(sys, "path") : NULL;
    PyObject *done = path ? py->CallMethod(path, "insert", "is", 0, folder) : NULL;
    if (!done) {
        exception_text(py, why, size);
    } else {
        py->DecRef(done);
        PyObject *imported = py->ImportModule(module);
        if (imported) py->DecRef(imported), imports = 1;
        else exception_text(py, why, size);
        done = py->CallMethod(path, "remove", "s", folder); /* pythonfmu3 puts it first itself */
        if (done) py->DecRef(done);
        else imports = 0, exception_text(py, why, size);
    }
    if (path) py->DecRef(path);
    if (sys) py->DecRef(sys);
    py->GILStateRelease(gil);
    return imports;
}

/* Whether the running interpreter's package `library` is `release` (else hsi_failure says which it is). */
int hsi_check_release(const char *library, const char *release)
{
    Python *py = &running;
    char why[MESSAGE / 2] = "";
    PyGILState_STATE gil = py->GILStateEnsure();
    PyObject *module = py->ImportModule(library), *version = module ? py->GetAttrString(module, "__version__") : NULL;
    const char *text = version ? py->AsUTF8(version) : NULL;
    int same = text && !strcmp(text, release);
    if (!text) exception_text(py, why, sizeof why);
    else if (!same) snprintf(why, sizeof why, "%s", text);
    if (version) py->DecRef(version);
    if (module) py->DecRef(module);
    py->GILStateRelease(gil);
    hsi_host_python_unfit = !same && hosts;
    if (!same)
        hsi_fail("the Python environment of %s has %s %s%s; this FMU's binary is %s %s's, whose Python half it "
                 "needs: install %s==%s there, or set HSI_COSIM_PYTHON to an environment that has it",
                 library_of(py), library, text ? "" : "none: ", why, library, release, library, release);
    return same;
}
