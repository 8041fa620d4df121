/* What the FMI functions out of process (remote_fmi2.c, remote_fmi3.c: one request each) use of remote.c (the
 * worker and its channel: a request to fill, its transaction, the reply to read) and of remote_shapes.c. */
#ifndef HSI_REMOTE_LINK_H
#define HSI_REMOTE_LINK_H

#include <stddef.h>

#include "wire.h"

/* The remote instance's request, emptied, to fill. */
Wire *remote_request(void *c);

/* The request sent as FMI function id, the worker's log lines passed to the host's logger, its reply read: the
 * status (Fatal, with one line, where the worker is gone). */
int remote_transact(void *c, int id);

/* The reply, read past its status. */
Wire *remote_reply(void *c);

/* A Real (Float64) set, deferred to the next request where its list was served directly (wire.h). */
int remote_set_reals(void *c, int id, const unsigned *vr, size_t nvr, const void *in, size_t size);

/* An empty request (the component only). */
int remote_call(void *c, int id);

/* The reply's next array copied to out where the status is below Error; Error where its size is not size. */
int remote_take(void *c, int status, void *out, size_t size);

/* A function not served out of process: Error, with one line. */
int remote_refuse(void *c, int id);

/* The instance freed in its worker, which ends; the remote record freed. */
void remote_free(void *c, int id);

/* ---- the shapes of the calls (remote_shapes.c): each packs its arguments and returns the status ---- */

/* get/set of values of a fixed size: size bytes for the valueReferences vr */
int remote_get_values(void *c, int id, const unsigned *vr, size_t nvr, void *out, size_t size);
int remote_set_values(void *c, int id, const unsigned *vr, size_t nvr, const void *in, size_t size);
/* A set sent at once (remote_set_values sends every set so but a deferred Real one). */
int remote_send_values(void *c, int id, const unsigned *vr, size_t nvr, const void *in, size_t size);

/* get/set of n strings (those got point into the reply: valid until the instance's next call) */
int remote_get_strings(void *c, int id, const unsigned *vr, size_t nvr, const char **out, size_t n);
int remote_set_strings(void *c, int id, const unsigned *vr, size_t nvr, const char *const *in, size_t n);

int remote_debug_logging(void *c, int id, int on, size_t n, const char *const categories[]);

/* setupExperiment (FMI 2.0), enterInitializationMode (FMI 3.0) */
int remote_experiment(void *c, int id, int tolerance_defined, double tolerance, double start, int stop_defined,
                      double stop);

/* The FMU states, the worker's pointers as words: one passed (and, where answers, one given back in *state). */
int remote_state_call(void *c, int id, void **state, int answers);
int remote_state_size(void *c, int id, void *state, size_t *size);
int remote_serialize(void *c, int id, void *state, unsigned char *bytes, size_t size);
int remote_deserialize(void *c, int id, const unsigned char *bytes, size_t size, void **state);

/* hsi_fwd_<name> set to r_<name>, which the compiler checks against the standard's type of the function. */
#define REMOTE_BIND(name)                 \
    {                                     \
        name##TYPE *checked = r_##name;   \
        hsi_fwd_##name = (void *)checked; \
    }

/* The six FMU-state functions of a version (their names and types differ between FMI 2.0 and 3.0 only in case):
 * r_<name> for each, on the shapes above. */
#define REMOTE_FMU_STATES(Status, Instance, State, Byte, Get, Set, Free, Size, Serialize, Deserialize)              \
    static Status r_##Get(Instance c, State *state) { return (Status)remote_state_call(c, ID_##Get, state, 1); } \
    static Status r_##Set(Instance c, State state) { return (Status)remote_state_call(c, ID_##Set, &state, 0); } \
    static Status r_##Free(Instance c, State *state)                                                             \
    {                                                                                                            \
        int status = remote_state_call(c, ID_##Free, state, 0);                                                  \
        if (status < HSI_ERROR) *state = NULL;                                                                   \
        return (Status)status;                                                                                   \
    }                                                                                                            \
    static Status r_##Size(Instance c, State state, size_t *size)                                                \
    {                                                                                                            \
        return (Status)remote_state_size(c, ID_##Size, state, size);                                             \
    }                                                                                                            \
    static Status r_##Serialize(Instance c, State state, Byte bytes[], size_t size)                              \
    {                                                                                                            \
        return (Status)remote_serialize(c, ID_##Serialize, state, (unsigned char *)bytes, size);                 \
    }                                                                                                            \
    static Status r_##Deserialize(Instance c, const Byte bytes[], size_t size, State *state)                     \
    {                                                                                                            \
        return (Status)remote_deserialize(c, ID_##Deserialize, (const unsigned char *)bytes, size, state);       \
    }

#endif
