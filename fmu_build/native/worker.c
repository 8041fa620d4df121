/* The worker's half of the out-of-process mode (remote.h): a process of the recorded Python, started by the
 * host's loader (remote.c), runs this same library in process: hsi_worker_main reads each request frame
 * (wire.h), makes the FMI call on its one instance, and answers with the model's log lines and one reply, in
 * the words that remote_fmi2.c and remote_fmi3.c pack and unpack. It ends when the instance is freed, or when
 * the host's end of the socket closes (the instance freed first, so that a model that drives hardware leaves it safe).
 */
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <unistd.h>

#include "fmi.h"
#include "remote.h"
#include "channel.h"
#include "direct.h"
#include "worker.h"

#define EXPORT __attribute__((visibility("default")))

static int worker_fd = -1;
static pthread_mutex_t send_lock = PTHREAD_MUTEX_INITIALIZER;

void worker_log(int status, const char *category, const char *message)
{
    static Wire line;
    pthread_mutex_lock(&send_lock);
    wire_clear(&line);
    put_u64(&line, (uint64_t)status);
    put_string(&line, category);
    put_string(&line, message);
    wire_send(worker_fd, ID_LOG, &line);
    pthread_mutex_unlock(&send_lock);
}

void *worker_room(int slot, size_t size)
{
    static Wire scratch[4];
    static uint64_t none;
    wire_clear(&scratch[slot]);
    wire_put(&scratch[slot], NULL, size);
    return scratch[slot].bad ? NULL : size ? scratch[slot].data : (void *)&none;
}

const unsigned *worker_vrs(Wire *in, size_t *n)
{
    const unsigned *p = get_array(in, n);
    *n /= sizeof *p;
    return p;
}

const char **worker_strings(Wire *in, size_t n)
{
    const char **v = n < WIRE_MAX / 8 ? worker_room(1, n * sizeof *v) : NULL;
    if (!v) in->bad = 1;
    for (size_t i = 0; v && i < n; i++) v[i] = get_string(in);
    return v;
}

void *worker_instance;

/* A Real set: served directly where direct.c serves its list (the reply's word after the status says so: the host
 * may then defer the list's next sets, wire.h), else as any call. */
static int serve_real_set(Wire *in, Wire *out)
{
    size_t at = in->at, nvr, size;
    const unsigned *vr = worker_vrs(in, &nvr);
    const double *value = get_array(in, &size);
    int direct = !in->bad && value && size % sizeof *value == 0 &&
                 hsi_set(worker_instance, vr, nvr, value, size / sizeof *value);
    int status = HSI_OK;
    if (!direct) {
        in->at = at;
        in->bad = 0;
        status = worker_serve(ID_SET_REAL, in, out);
    }
    put_u64(out, (uint64_t)direct);
    return status;
}

static int serve(uint32_t kind, Wire *in, Wire *out)
{
    return kind == ID_SET_REAL ? serve_real_set(in, out) : worker_serve(kind, in, out);
}

/* The sets deferred to this request (wire.h), made first: the worst status (OK where they were served directly,
 * as they were when the host deferred them), with a line where one was not. */
static int serve_deferred(Wire *in)
{
    static Wire discarded;
    int worst = HSI_OK;
    for (uint64_t n = get_u64(in), i = 0; i < n && !in->bad; i++) {
        uint32_t kind = (uint32_t)get_u64(in);
        wire_clear(&discarded);
        int status = kind == ID_SET_REAL ? serve_real_set(in, &discarded) : (in->bad = 1, HSI_ERROR);
        if (status > worst) worst = status;
    }
    if (worst != HSI_OK && !in->bad)
        worker_log(worst, "logStatusError", "out of process: a set deferred to this call was not served directly");
    return worst;
}

/* How long to poll for the next request after answering one of this kind: budget, where the host sent the next
 * one soon the last time (within a doStep's set, step and get), else not at all (the host is busy with the other
 * instances: a worker that polled would take a core from it). Soon is within four budgets, since a gap measured
 * after a sleep includes the host's own polling and the wake-up. */
static int64_t spin_after(uint32_t kind, const int64_t *gap, int64_t budget)
{
    return kind < ID_LOG && gap[kind] < 4 * budget ? budget : 0;
}

EXPORT int hsi_worker_main(int fd, int memfd)
{
    hsi_serving = 1;
    worker_fd = fd;
    const char *setting = getenv("HSI_COSIM_WORKER_SPIN");
    const int64_t budget = (int64_t)((setting && *setting ? strtod(setting, NULL) : 50.0) * 1000);
    static int64_t gap[ID_LOG]; /* ns from the answer of a kind to the next request, the last time */
    Channel channel;
    if (!channel_attach(&channel, fd, memfd)) return 1;
    Wire in = {0}, out = {0};
    uint32_t last = ID_INSTANTIATE;
    for (;;) {
        uint32_t kind = 0;
        int64_t answered = wire_now_ns();
        if (!channel_next(&channel, &kind, &in, spin_after(last, gap, budget))) break; /* the host is gone */
        gap[last] = wire_now_ns() - answered;
        int deferred = worker_instance && (kind & DEFERRED_SETS) ? serve_deferred(&in) : HSI_OK;
        kind &= ~DEFERRED_SETS;
        last = kind < ID_LOG ? kind : ID_INSTANTIATE;
        wire_clear(&out);
        put_u64(&out, 0); /* the status, written once known */
        int status = kind == ID_INSTANTIATE ? (worker_instance ? HSI_ERROR : worker_instantiate(&in))
                     : worker_instance ? serve(kind, &in, &out) : HSI_ERROR;
        if (deferred > status) status = deferred;
        if (in.bad || out.bad) {
            char text[160];
            snprintf(text, sizeof text, "out of process: a malformed request or reply (function %u)", kind);
            worker_log(HSI_ERROR, "logStatusError", text);
            wire_clear(&out);
            put_u64(&out, 0);
            status = HSI_ERROR;
        }
        *(uint64_t *)out.data = (uint64_t)status;
        if (!channel_answer(&channel, &out) || !worker_instance) break; /* freed, or never made */
    }
    if (worker_instance) worker_free(); /* the host went without freeing it */
    fflush(NULL);
    _exit(0); /* not Python's finalization: the model is freed, and nothing else of this process matters */
}
