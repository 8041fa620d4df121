/* The shapes of the FMI calls out of process (remote_link.h): how the arguments common to several functions are
 * packed into a request (wire.h) and their answers unpacked; worker2.c and worker3.c read and write the same words
 * in the same order. */
#include <stdint.h>

#include "remote_link.h"

int remote_get_values(void *c, int id, const unsigned *vr, size_t nvr, void *out, size_t size)
{
    Wire *w = remote_request(c);
    put_array(w, vr, nvr * sizeof *vr);
    put_u64(w, size);
    return remote_take(c, remote_transact(c, id), out, size);
}

int remote_send_values(void *c, int id, const unsigned *vr, size_t nvr, const void *in, size_t size)
{
    Wire *w = remote_request(c);
    put_array(w, vr, nvr * sizeof *vr);
    put_array(w, in, size);
    return remote_transact(c, id);
}

int remote_set_values(void *c, int id, const unsigned *vr, size_t nvr, const void *in, size_t size)
{
    if (id == ID_SET_REAL) return remote_set_reals(c, id, vr, nvr, in, size); /* perhaps deferred (remote.c) */
    return remote_send_values(c, id, vr, nvr, in, size);
}

int remote_get_strings(void *c, int id, const unsigned *vr, size_t nvr, const char **out, size_t n)
{
    Wire *w = remote_request(c);
    put_array(w, vr, nvr * sizeof *vr);
    put_u64(w, n);
    Wire *in = remote_reply(c);
    int status = remote_transact(c, id);
    for (size_t i = 0; status < HSI_ERROR && i < n; i++) out[i] = get_string(in);
    return status < HSI_ERROR && in->bad ? HSI_ERROR : status;
}

int remote_set_strings(void *c, int id, const unsigned *vr, size_t nvr, const char *const *in, size_t n)
{
    Wire *w = remote_request(c);
    put_array(w, vr, nvr * sizeof *vr);
    put_u64(w, n);
    for (size_t i = 0; i < n; i++) put_string(w, in[i]);
    return remote_transact(c, id);
}

int remote_debug_logging(void *c, int id, int on, size_t n, const char *const categories[])
{
    Wire *w = remote_request(c);
    put_u64(w, (uint64_t)on);
    put_u64(w, n);
    for (size_t i = 0; i < n; i++) put_string(w, categories[i]);
    return remote_transact(c, id);
}

/* setupExperiment (FMI 2.0), enterInitializationMode (FMI 3.0) */
int remote_experiment(void *c, int id, int tolerance_defined, double tolerance, double start, int stop_defined,
                      double stop)
{
    Wire *w = remote_request(c);
    put_u64(w, (uint64_t)tolerance_defined);
    put_f64(w, tolerance);
    put_f64(w, start);
    put_u64(w, (uint64_t)stop_defined);
    put_f64(w, stop);
    return remote_transact(c, id);
}

/* The FMU states: the worker's own pointers, opaque to the host. */
int remote_state_call(void *c, int id, void **state, int answers)
{
    Wire *w = remote_request(c);
    put_u64(w, (uint64_t)(uintptr_t)*state);
    Wire *in = remote_reply(c);
    int status = remote_transact(c, id);
    uint64_t given = get_u64(in);
    if (status < HSI_ERROR && answers) *state = (void *)(uintptr_t)given;
    return status;
}

int remote_state_size(void *c, int id, void *state, size_t *size)
{
    put_u64(remote_request(c), (uint64_t)(uintptr_t)state);
    Wire *in = remote_reply(c);
    int status = remote_transact(c, id);
    uint64_t n = get_u64(in);
    if (status < HSI_ERROR) *size = (size_t)n;
    return status;
}

int remote_serialize(void *c, int id, void *state, unsigned char *bytes, size_t size)
{
    Wire *w = remote_request(c);
    put_u64(w, (uint64_t)(uintptr_t)state);
    put_u64(w, size);
    return remote_take(c, remote_transact(c, id), bytes, size);
}

int remote_deserialize(void *c, int id, const unsigned char *bytes, size_t size, void **state)
{
    Wire *w = remote_request(c);
    put_array(w, bytes, size);
    put_u64(w, (uint64_t)(uintptr_t)*state);
    Wire *in = remote_reply(c);
    int status = remote_transact(c, id);
    uint64_t given = get_u64(in);
    if (status < HSI_ERROR) *state = (void *)(uintptr_t)given;
    return status;
}

