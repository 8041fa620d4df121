/* The Python environment an FMU's interpreter starts on: the record the build wrote
 * (resources/python_environment.txt: version, executable, libpython, site-packages, required modules), or the
 * environment HSI_COSIM_PYTHON names (docs/fmus.md, "Native hosts"). Files and paths only: no Python here.
 */
#define _GNU_SOURCE
#include <dirent.h>
#include <dlfcn.h>
#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "python_record.h"

char hsi_failure[MESSAGE];

void hsi_fail(const char *format, ...)
{
    va_list args;
    va_start(args, format);
    vsnprintf(hsi_failure, sizeof hsi_failure, format, args);
    va_end(args);
    for (char *p = hsi_failure; *p; p++)
        if (*p == '\n' || *p == '\r') *p = ' '; /* one line */
}


int hsi_is_file(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

int hsi_is_dir(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0 && S_ISDIR(st.st_mode);
}

/* This library's folder (binaries/<platform>), found from the address of one of its functions. */
int hsi_own_folder(char *out, size_t size)
{
    Dl_info info;
    if (!dladdr((void *)hsi_own_folder, &info) || !info.dli_fname) return 0;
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
        hsi_fail("cannot read %s (%s): the FMU's resources are incomplete", path, strerror(errno));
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
        hsi_fail("%s names no Python version", path);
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
    if (!hsi_is_dir(path)) {
        char found[64] = "no Python";
        snprintf(path, sizeof path, "%s/lib", root);
        DIR *lib = opendir(path);
        for (struct dirent *e; lib && (e = readdir(lib));)
            if (!strncmp(e->d_name, "python3.", 8)) snprintf(found, sizeof found, "Python %s", e->d_name + 6);
        if (lib) closedir(lib);
        hsi_fail("%s holds %s; this FMU needs a Python %s environment's folder", env->origin, found, env->version);
        return 0;
    }
    const char *names[] = {"python%s", "python3", "python"};
    env->executable[0] = '\0';
    for (int i = 0; i < 3 && !env->executable[0]; i++) {
        char name[32];
        snprintf(name, sizeof name, names[i], env->version);
        snprintf(path, sizeof path, "%s/bin/%s", root, name);
        if (hsi_is_file(path)) snprintf(env->executable, sizeof env->executable, "%s", path);
    }
    if (!env->executable[0]) {
        hsi_fail("%s has no bin/python3", env->origin);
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
    const char *multiarch = "x86_64-linux-gnu"; /* the loader is built for x86_64 only (loader.c) */
    const char *patterns[] = {"%s/lib/libpython%s.so.1.0", "%s/lib/libpython%s.so", "%s/lib/%s/libpython%s.so.1.0"};
    env->libpython[0] = '\0';
    for (int i = 0; i < 3 && !env->libpython[0]; i++) {
        if (i < 2) snprintf(path, sizeof path, patterns[i], base, env->version);
        else snprintf(path, sizeof path, patterns[i], base, multiarch, env->version);
        if (hsi_is_file(path)) snprintf(env->libpython, sizeof env->libpython, "%s", path);
    }
    if (!env->libpython[0]) /* the system's, by its soname */
        snprintf(env->libpython, sizeof env->libpython, "libpython%s.so.1.0", env->version);
    return 1;
}

/* The record the build wrote (resources/python_environment.txt): the FMU's Python version and environment. */
int hsi_read_own_record(Environment *env)
{
    char folder[PATHLEN], path[PATHLEN];
    if (!hsi_own_folder(folder, sizeof folder)) {
        hsi_fail("cannot find the FMU's own folder");
        return 0;
    }
    snprintf(path, sizeof path, "%s/../../resources/python_environment.txt", folder);
    return read_record(path, env);
}

/* The environment to start (its record read): the one recorded at build time, or HSI_COSIM_PYTHON's. */
int hsi_find_environment(Environment *env)
{
    const char *variable = getenv("HSI_COSIM_PYTHON");
    if (variable && *variable) return from_variable(variable, env);
    snprintf(env->origin, sizeof env->origin, "the Python environment the FMU was built from (%s)", env->executable);
    if (!hsi_is_file(env->executable)) {
        hsi_fail("%s is gone: set HSI_COSIM_PYTHON to a Python %s environment that has %s", env->origin,
             env->version, env->requires);
        return 0;
    }
    return 1;
}
