/* What the worker's FMI calls (worker2.c, worker3.c: one request each, unpacked in the words that remote_fmi2.c
 * and remote_fmi3.c pack) share with its loop (worker.c). */
#ifndef HSI_WORKER_H
#define HSI_WORKER_H

#include "wire.h"

/* The worker's one instance (the loader's record, served in process); NULL before and after. */
extern void *worker_instance;

/* A line the model logged, to the host's logger, as the model gave it. */
void worker_log(int status, const char *category, const char *message);

/* A scratch array (slot 0-3) of size bytes for what a call writes; NULL when out of memory. */
void *worker_room(int slot, size_t size);

/* A valueReference array read in place (*n its count), and n strings read into an array of pointers (slot 1). */
const unsigned *worker_vrs(Wire *in, size_t *n);
const char **worker_strings(Wire *in, size_t n);

/* The instantiation request served (worker_instance made): its status. */
int worker_instantiate(Wire *in);

/* One request of FMI function `kind` on the instance: its status, and what it answers in out. */
int worker_serve(uint32_t kind, Wire *in, Wire *out);

/* The instance freed. */
void worker_free(void);

#endif
