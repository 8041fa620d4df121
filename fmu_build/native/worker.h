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

/* The cases of the six FMU-state functions of a version in a switch on the request's kind (c the instance): the
 * states are the worker's own pointers, as words. */
#define WORKER_FMU_STATES(State, Byte, Get, Set, Free, Size, Serialize, Deserialize) \
    case ID_##Get: {                                                                  \
        State state = (State)(uintptr_t)get_u64(in);                                  \
        int status = Get(c, &state);                                                  \
        put_u64(out, (uint64_t)(uintptr_t)state);                                     \
        return status;                                                                \
    }                                                                                 \
    case ID_##Set: return Set(c, (State)(uintptr_t)get_u64(in));                      \
    case ID_##Free: {                                                                 \
        State state = (State)(uintptr_t)get_u64(in);                                  \
        return Free(c, &state);                                                       \
    }                                                                                 \
    case ID_##Size: {                                                                 \
        size_t size = 0;                                                              \
        int status = Size(c, (State)(uintptr_t)get_u64(in), &size);                   \
        put_u64(out, size);                                                           \
        return status;                                                                \
    }                                                                                 \
    case ID_##Serialize: {                                                            \
        State state = (State)(uintptr_t)get_u64(in);                                  \
        size_t size = (size_t)get_u64(in);                                            \
        Byte *bytes = worker_room(0, size);                                           \
        if (!bytes) return in->bad = 1, HSI_ERROR;                                    \
        int status = Serialize(c, state, bytes, size);                                \
        put_array(out, bytes, size);                                                  \
        return status;                                                                \
    }                                                                                 \
    case ID_##Deserialize: {                                                          \
        size_t size;                                                                  \
        const Byte *bytes = get_array(in, &size);                                     \
        State state = (State)(uintptr_t)get_u64(in);                                  \
        if (in->bad) return HSI_ERROR;                                                \
        int status = Deserialize(c, bytes, size, &state);                             \
        put_u64(out, (uint64_t)(uintptr_t)state);                                     \
        return status;                                                                \
    }

#endif
