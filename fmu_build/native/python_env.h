/* Finding or starting the Python interpreter (python_env.c), for loader.c. */
#ifndef HSI_PYTHON_ENV_H
#define HSI_PYTHON_ENV_H

#include <stddef.h>

#define MESSAGE 1024
#define PATHLEN 4096

/* Why loading failed (one line), repeated at every later instantiation; empty while nothing failed. */
extern char hsi_failure[MESSAGE];
void hsi_fail(const char *format, ...) __attribute__((format(printf, 1, 2)));

/* This library's folder (binaries/<platform>): 1 when found. */
int hsi_own_folder(char *out, size_t size);

/* 1 when a Python interpreter runs in the process (the host's, or one started here), else hsi_failure says why.
 * Called with the loader's lock held. */
int hsi_ensure_python(void);

/* Set where hsi_ensure_python or hsi_check_release failed on the host's own interpreter (not started, of another
 * version, without the FMU's release of pythonfmu): the FMU can still run out of process (remote.h). */
extern int hsi_host_python_unfit;

/* After hsi_ensure_python: import the module named from folder (sys.path as it was after): 1 when it imports,
 * else 0 with why ("Type: text"). Takes the GIL. */
int hsi_import_model(const char *folder, const char *module, char *why, size_t size);

/* After hsi_ensure_python: 1 when the interpreter's package `library` is of `release`, else 0 with hsi_failure
 * saying which it has (components/fmus/pythonfmu_contract.py). Takes the GIL. */
int hsi_check_release(const char *library, const char *release);

#endif
