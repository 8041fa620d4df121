/* The shared-memory channel of the out-of-process mode (channel.h). Each side writes its frame into its area,
 * then publishes it by storing the request's sequence number; the other side polls that number for spin_ns
 * (a call answered within it costs no system call: waking a sleeping process costs tens of microseconds on a
 * virtual machine), then says it sleeps and waits on the number with a futex, which the writer wakes. The
 * sequentially consistent stores and loads on both sides (flag, then number; number, then flag) leave no
 * wake-up lost; the waits are also bounded (10 ms), so that each side looks at the socket for its peer's end.
 */
#define _GNU_SOURCE
#include <linux/futex.h>
#include <limits.h>
#include <poll.h>
#include <sys/mman.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

#include "channel.h"

#define CONTROL_SIZE 4096
#define MAPPING_SIZE ((size_t)CONTROL_SIZE + 2 * (size_t)WIRE_MAX)
#define SLICE_MS 10 /* a sleeping side looks at the socket this often */

static void futex_wait(_Atomic uint32_t *word, uint32_t value, int ms)
{
    struct timespec limit = {ms / 1000, (long)(ms % 1000) * 1000000};
    syscall(SYS_futex, (uint32_t *)word, FUTEX_WAIT, value, &limit, NULL, 0);
}

static void futex_wake(_Atomic uint32_t *word)
{
    syscall(SYS_futex, (uint32_t *)word, FUTEX_WAKE, INT_MAX, NULL, NULL, 0);
}

static int map(Channel *channel, int fd, int memfd)
{
    void *shared = mmap(NULL, MAPPING_SIZE, PROT_READ | PROT_WRITE, MAP_SHARED, memfd, 0);
    if (shared == MAP_FAILED) return 0;
    channel->fd = fd;
    channel->control = shared;
    channel->requests = (unsigned char *)shared + CONTROL_SIZE;
    channel->replies = channel->requests + WIRE_MAX;
    channel->sequence = 0;
    return 1;
}

int channel_create(Channel *channel, int fd, int *memfd)
{
    *memfd = memfd_create("hsi-cosim-worker", MFD_CLOEXEC);
    if (*memfd < 0) return 0;
    if (ftruncate(*memfd, (off_t)MAPPING_SIZE) != 0 || !map(channel, fd, *memfd)) {
        close(*memfd);
        *memfd = -1;
        return 0;
    }
    return 1;
}

int channel_attach(Channel *channel, int fd, int memfd) { return map(channel, fd, memfd); }

void channel_close(Channel *channel)
{
    if (channel->control) munmap(channel->control, MAPPING_SIZE);
    channel->control = NULL;
}

/* Wait until *word is `value`: polled for spin_ns, then slept on in slices, *waits said; 1 when it is, 0 after
 * a slice in which between() returned 0 (the peer gone, or the time up). */
static int await(_Atomic uint32_t *word, uint32_t value, _Atomic uint32_t *waits, int64_t spin_ns,
                 int (*between)(void *), void *context)
{
    if (spin_ns > 0) {
        for (int64_t until = wire_now_ns() + spin_ns; wire_now_ns() < until;) {
            for (int i = 0; i < 64; i++) {
                if (atomic_load(word) == value) return 1;
                __builtin_ia32_pause();
            }
        }
    }
    for (;;) {
        atomic_store(waits, 1);
        uint32_t seen = atomic_load(word);
        if (seen != value) futex_wait(word, seen, SLICE_MS);
        atomic_store(waits, 0);
        if (atomic_load(word) == value) return 1;
        if (!between(context)) return 0;
    }
}

static void copy_in(Wire *into, const unsigned char *from, uint32_t size)
{
    wire_clear(into);
    wire_put(into, from, size);
    into->size = size; /* sizes are whole words */
}

/* ---- the host's side ------------------------------------------------------------------------------- */

int channel_request(Channel *channel, uint32_t kind, const Wire *payload)
{
    if (payload->size > WIRE_MAX) return 0;
    Control *control = channel->control;
    if (payload->size) memcpy(channel->requests, payload->data, payload->size);
    control->request_kind = kind;
    control->request_size = (uint32_t)payload->size;
    atomic_store(&control->request, ++channel->sequence);
    if (atomic_load(&control->worker_waits)) futex_wake(&control->request);
    return 1;
}

typedef struct {
    Channel *channel;
    void (*log)(void *, Wire *);
    void *context;
    Wire frame;
    int64_t deadline;
    int gone, late;
} Waiting;

/* The log lines waiting on the socket passed on: 0 when the worker's end is closed. */
static int drain(Waiting *w)
{
    struct pollfd ready = {.fd = w->channel->fd, .events = POLLIN};
    while (poll(&ready, 1, 0) > 0) {
        uint32_t kind = 0;
        if (wire_recv(w->channel->fd, &kind, &w->frame, 1000) <= 0 || kind != ID_LOG) return 0;
        w->log(w->context, &w->frame);
    }
    return !(ready.revents & (POLLHUP | POLLERR));
}

static int still_waiting(void *context)
{
    Waiting *w = context;
    if (!drain(w)) return !(w->gone = 1);
    if (w->deadline && wire_now_ns() > w->deadline) return !(w->late = 1);
    return 1;
}

int channel_reply(Channel *channel, Wire *reply, int timeout_ms, int64_t spin_ns, void (*log)(void *, Wire *),
                  void *context)
{
    Control *control = channel->control;
    Waiting w = {channel, log, context, {0}, timeout_ms > 0 ? wire_now_ns() + (int64_t)timeout_ms * 1000000 : 0, 0, 0};
    int got = await(&control->reply, channel->sequence, &control->host_waits, spin_ns, still_waiting, &w);
    if (got) drain(&w); /* the lines sent before it (the worker may have ended since: the reply stands) */
    if (got && (control->reply_kind != ID_REPLY || control->reply_size > WIRE_MAX)) got = 0;
    if (got) copy_in(reply, channel->replies, control->reply_size);
    free(w.frame.data);
    return got ? 1 : w.late && !w.gone ? -1 : 0;
}

/* ---- the worker's side ----------------------------------------------------------------------------- */

static int host_there(void *context)
{
    Channel *channel = context;
    struct pollfd ready = {.fd = channel->fd, .events = POLLIN};
    return poll(&ready, 1, 0) == 0; /* the host never writes to the socket: readable means closed */
}

int channel_next(Channel *channel, uint32_t *kind, Wire *request, int64_t spin_ns)
{
    Control *control = channel->control;
    if (!await(&control->request, channel->sequence + 1, &control->worker_waits, spin_ns, host_there, channel))
        return 0;
    channel->sequence++;
    if (control->request_size > WIRE_MAX) return 0;
    *kind = control->request_kind;
    copy_in(request, channel->requests, control->request_size);
    return 1;
}

int channel_answer(Channel *channel, const Wire *payload)
{
    if (payload->size > WIRE_MAX) return 0;
    Control *control = channel->control;
    if (payload->size) memcpy(channel->replies, payload->data, payload->size);
    control->reply_kind = ID_REPLY;
    control->reply_size = (uint32_t)payload->size;
    atomic_store(&control->reply, channel->sequence);
    if (atomic_load(&control->host_waits)) futex_wake(&control->reply);
    return 1;
}
