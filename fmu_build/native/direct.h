/* The loader's instance record and its direct access (direct.c), and what the exported FMI functions that use
 * it (wrapped.c) and the instantiation (loader.c) call.
 *
 * The host's component is an HsiInstance whose first field is pythonfmu's component: the forwarding
 * trampolines of loader.c load it from there, and wrapped.c serves getReal/setReal of vector elements and
 * doStep through direct.c without pythonfmu (components/fmus/access.py says what the slave shares).
 */
#ifndef HSI_DIRECT_H
#define HSI_DIRECT_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stddef.h>
#include <stdint.h>

#define LISTS_MAX 65536 /* valueReference lists kept per direction; past it the cache starts again */
enum { HSI_OK = 0, HSI_DISCARD = 2, HSI_ERROR = 3, HSI_FATAL = 4 }; /* the FMI 2.0 and 3.0 status values */

typedef struct {
    int used;
    uint64_t hash; /* of vrs */
    unsigned *vrs; /* the host's list, copied */
    size_t nvr;
    int served; /* 0: pythonfmu serves it */
    int64_t *positions; /* of its elements in the store */
    size_t count;
    unsigned char stale_if[2]; /* the slave's Plan.stale_if: a set marks the outputs stale, [running, initializing] */
    int inputs; /* every element is an input: fmi2SetRealInputDerivatives may give its derivatives */
} VrList;

typedef struct {
    VrList *slots; /* open addressing, linear probing; a power of two of them, at most 3/4 used; NULL: none yet */
    size_t capacity, used;
} VrListCache;

typedef struct HsiInstance {
    void *component; /* pythonfmu's: first, the trampolines load it */
    PyObject *slot; /* the list the slave offers its access in, during instantiation */
    PyObject *access; /* the offered tuple, which owns the objects below; NULL: no direct access */
    PyObject *refresh, *do_step, *plan, *log_queue, *output_rates;
    Py_buffer store, flags, rates, out_rates;
    double *values, *rates_of; /* rates: the first, then the second derivatives, each the store's size */
    double *out_rates_of; /* the outputs' derivatives, order 1 to out_orders, each the store's size */
    size_t out_orders;
    unsigned char *flag;
    VrListCache gets, sets;
    double start_time; /* of fmi2SetupExperiment (FMI 2.0) */
    double last_successful_time; /* of the last direct doStep, the start time before the first */
    int terminated;
    int remote; /* out of process (remote.h): the component is the remote instance, no direct access */
    const char *path; /* which path serves getReal/setReal and doStep, and why (hsi_end logs it) */
    void (*flush_log)(struct HsiInstance *); /* what the slave logged during a direct call, to the host */
} HsiInstance;

/* The trampolines of loader.c load pythonfmu's component from the record's first 8 bytes. */
_Static_assert(offsetof(HsiInstance, component) == 0, "pythonfmu's component must be the record's first field");

/* Before pythonfmu instantiates: a new record, which passes the slave's log on with flush_log, and the slot in
 * which the slave offers its direct access (none where remote); NULL when out of memory. */
HsiInstance *hsi_begin(void (*flush_log)(HsiInstance *), int remote);

/* After: the record, now the host's component, or NULL (the record freed) when pythonfmu's is NULL. Its path
 * says which path serves it and why (the loader logs it once, where logging is on). */
void *hsi_end(HsiInstance *record, void *component);

/* A set, a get (its status in *status) or a doStep served directly: 1 when served, 0 for pythonfmu's path. */
int hsi_set(HsiInstance *record, const unsigned *vr, size_t nvr, const double *value, size_t nvalue);
int hsi_get(HsiInstance *record, const unsigned *vr, size_t nvr, double *value, size_t nvalue, int *status);
int hsi_step(HsiInstance *record, double t, double h); /* the status; only where record->access */

/* fmi2SetRealInputDerivatives of vector elements, orders 1 and 2 (the slave uses them over the next step):
 * 1 when served (its status in *status), 0 for pythonfmu's path. */
int hsi_rates(HsiInstance *record, const unsigned *vr, size_t nvr, const int *order, const double *value, int *status);

/* fmi2GetRealOutputDerivatives of vector elements (the slave computes them, once per call): 1 when served (its
 * status in *status), 0 for pythonfmu's path. */
int hsi_output_rates(HsiInstance *record, const unsigned *vr, size_t nvr, const int *order, double *value, int *status);

/* pythonfmu's reset (a new slave, whose offer is taken as at instantiation), its free (the record freed too),
 * and direct access given up. */
int hsi_reset(HsiInstance *record, int (*reset)(void *));
void hsi_free(HsiInstance *record, void (*free_instance)(void *));
void hsi_release(HsiInstance *record);


#endif
