/* The channel between an FMU's loader in its host and its worker (remote.c, worker.c): the request and the reply
 * of each call in shared memory (a memfd both map), their arrival signalled by a sequence number that the other
 * side polls for a while and then waits on with a futex; a socket pair beside it carries the worker's log lines
 * and tells each side when the other is gone (its end closes when its process ends, however it ends).
 */
#ifndef HSI_CHANNEL_H
#define HSI_CHANNEL_H

#include <stdatomic.h>
#include <stdint.h>

#include "wire.h"

typedef struct {
    _Atomic uint32_t request, reply;            /* the sequence numbers of the last request and reply written */
    _Atomic uint32_t host_waits, worker_waits;  /* 1 while that side sleeps on the futex */
    uint32_t request_kind, request_size, reply_kind, reply_size;
} Control;

typedef struct {
    int fd;           /* this side's end of the socket pair */
    Control *control; /* the shared mapping: the control block, then the request area, then the reply area */
    unsigned char *requests, *replies;
    uint32_t sequence; /* of the last request sent (host) or served (worker) */
} Channel;

/* The host's side: a new shared mapping (its memfd in *memfd, to give the worker) beside the socket fd. 1 when
 * made, else 0 with errno set. */
int channel_create(Channel *channel, int fd, int *memfd);

/* The worker's side, on the socket and the memfd it was given: 1 when mapped. */
int channel_attach(Channel *channel, int fd, int memfd);

void channel_close(Channel *channel);

/* The host sends a request (kind, payload): 1 when written, 0 where it does not fit (WIRE_MAX). */
int channel_request(Channel *channel, uint32_t kind, const Wire *payload);

/* The host waits for the reply, polling for spin_ns, then sleeping, at most timeout_ms in all; every log line
 * the worker sent before it is passed to log(context, its frame) first. 1 with the reply's payload in reply, 0
 * when the worker is gone, -1 on the timeout. */
int channel_reply(Channel *channel, Wire *reply, int timeout_ms, int64_t spin_ns, void (*log)(void *, Wire *),
                  void *context);

/* The worker waits for the next request (polling for spin_ns, then sleeping): 1 with it in kind and request, 0
 * when the host is gone. */
int channel_next(Channel *channel, uint32_t *kind, Wire *request, int64_t spin_ns);

/* The worker answers the request it was given last: 1 when written. */
int channel_answer(Channel *channel, const Wire *payload);

#endif
