/* The Python environment an FMU's interpreter starts on (python_record.c), for python_env.c. */
#ifndef HSI_PYTHON_RECORD_H
#define HSI_PYTHON_RECORD_H

#include "python_env.h"

typedef struct {
    char version[16];      /* "3.11" */
    char executable[PATHLEN]; /* its python, from which Python finds its prefix and a venv's site-packages */
    char libpython[PATHLEN];
    char sites[8][PATHLEN];   /* site-packages folders added with site.addsitedir */
    int nsites;
    char requires[512];    /* comma-separated modules the FMU imports */
    char origin[PATHLEN];     /* where the environment came from, for messages */
} Environment;

/* The record the build wrote (resources/python_environment.txt): 1 when read, else 0 (hsi_failure says why). */
int hsi_read_own_record(Environment *env);

/* The environment to start (its record read): the one recorded at build time, or HSI_COSIM_PYTHON's; 1 when it
 * is there, else 0 (hsi_failure says why). */
int hsi_find_environment(Environment *env);

/* Whether a path is a regular file, a folder. */
int hsi_is_file(const char *path);
int hsi_is_dir(const char *path);

#endif
