/* The frames between an FMU's loader in its host and the worker process that runs its model out of process
 * (remote.c, worker.c; docs/fmus.md, "Out of process"). A frame is a kind and a payload of 8-byte words:
 * integers, doubles, and arrays as their byte count and bytes padded to a word, so that every array is read in
 * place, aligned. A request's kind is the FMI function's number (ID_<name>); the worker answers with any number
 * of LOG frames on the socket (what the model logged during the call) and one REPLY in shared memory
 * (channel.h), whose first word is the status.
 */
#ifndef HSI_WIRE_H
#define HSI_WIRE_H

#include <errno.h>
#include <poll.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/uio.h>
#include <time.h>

#include "forward.h"

#define WIRE_NULL UINT64_MAX /* the byte count of a NULL array or string */
#define WIRE_MAX (1u << 26)   /* no frame is larger (64 MiB: the shared areas of channel.c) */

#define ID_OF(name) ID_##name,
enum { FORWARDED(ID_OF) WRAPPED(ID_OF) ID_INSTANTIATE, ID_LOG, ID_REPLY };
#undef ID_OF

/* Deferred sets: a set of Real (Float64) values whose list the worker served directly (direct.c: OK in any state,
 * no Python, no log line) is not sent on its own; the host's next request carries it. That request's kind has
 * DEFERRED_SETS added, and its words start with the count of sets and, per set, its function id and the words of
 * its own request; the worker makes them first, in order (remote.c, worker.c). */
#define DEFERRED_SETS 0x80000000u

/* The FMI 3.0 types of fixed size whose get and set go out of process as values (remote_fmi3.c, worker3.c). */
#define FMI3_VALUE_TYPES(X)                                                                                  \
    X(Float32, fmi3Float32) X(Float64, fmi3Float64) X(Int8, fmi3Int8) X(UInt8, fmi3UInt8) X(Int16, fmi3Int16) \
    X(UInt16, fmi3UInt16) X(Int32, fmi3Int32) X(UInt32, fmi3UInt32) X(Int64, fmi3Int64) X(UInt64, fmi3UInt64) \
    X(Boolean, fmi3Boolean)
#if HSI_FMI_VERSION == 2
#define ID_SET_REAL ID_fmi2SetReal
#define ID_RESET ID_fmi2Reset
#else
#define ID_SET_REAL ID_fmi3SetFloat64
#define ID_RESET ID_fmi3Reset
#endif

typedef struct {
    uint32_t size, kind;
} FrameHeader;

typedef struct {
    unsigned char *data; /* malloc'ed: aligned for any array read in place */
    size_t size, cap, at; /* written, allocated, read */
    int bad;              /* out of memory, or read past the end: the frame is refused */
} Wire;

static inline void wire_clear(Wire *w)
{
    w->size = w->at = 0;
    w->bad = 0;
}

static inline void wire_put(Wire *w, const void *p, size_t n)
{
    size_t padded = (n + 7) & ~(size_t)7;
    if (w->bad || w->size + padded > WIRE_MAX) {
        w->bad = 1;
        return;
    }
    if (w->size + padded > w->cap) {
        size_t cap = w->cap ? w->cap : 256;
        while (cap < w->size + padded) cap *= 2;
        unsigned char *grown = realloc(w->data, cap);
        if (!grown) {
            w->bad = 1;
            return;
        }
        w->data = grown;
        w->cap = cap;
    }
    if (p && n) memcpy(w->data + w->size, p, n);
    memset(w->data + w->size + (p ? n : 0), 0, padded - (p ? n : 0)); /* no p: n zero bytes */
    w->size += padded;
}

static inline void put_u64(Wire *w, uint64_t v) { wire_put(w, &v, 8); }
static inline void put_f64(Wire *w, double v) { wire_put(w, &v, 8); }

static inline void put_array(Wire *w, const void *p, size_t n)
{
    put_u64(w, p ? n : WIRE_NULL);
    if (p) wire_put(w, p, n);
}

static inline void put_string(Wire *w, const char *s) { put_array(w, s, s ? strlen(s) + 1 : 0); }

static inline const void *wire_take(Wire *w, size_t n)
{
    size_t padded = (n + 7) & ~(size_t)7;
    if (w->bad || padded < n || w->size - w->at < padded) {
        w->bad = 1;
        return NULL;
    }
    const void *p = w->data + w->at;
    w->at += padded;
    return p;
}

static inline uint64_t get_u64(Wire *w)
{
    const uint64_t *p = wire_take(w, 8);
    return p ? *p : 0;
}

static inline double get_f64(Wire *w)
{
    const double *p = wire_take(w, 8);
    return p ? *p : 0.0;
}

/* An array read in place (NULL for a NULL one; *n its byte count). */
static inline const void *get_array(Wire *w, size_t *n)
{
    uint64_t size = get_u64(w);
    *n = 0;
    if (size == WIRE_NULL || w->bad) return NULL;
    const void *p = wire_take(w, (size_t)size);
    if (p) *n = (size_t)size;
    return p;
}

static inline const char *get_string(Wire *w)
{
    size_t n;
    const char *s = get_array(w, &n);
    if (s && (n == 0 || s[n - 1] != '\0')) w->bad = 1;
    return w->bad ? NULL : s;
}

/* One frame out: 1 when sent, 0 when the peer is gone (no SIGPIPE: MSG_NOSIGNAL). */
static inline int wire_send(int fd, uint32_t kind, const Wire *w)
{
    FrameHeader header = {(uint32_t)w->size, kind};
    struct iovec parts[2] = {{&header, sizeof header}, {w->data, w->size}};
    struct msghdr message = {.msg_iov = parts, .msg_iovlen = w->size ? 2 : 1};
    size_t left = sizeof header + w->size;
    while (left) {
        ssize_t sent = sendmsg(fd, &message, MSG_NOSIGNAL);
        if (sent < 0 && errno == EINTR) continue;
        if (sent <= 0) return 0;
        left -= (size_t)sent;
        while (sent > 0 && message.msg_iovlen) { /* a partial send: move past what went */
            size_t part = message.msg_iov->iov_len < (size_t)sent ? message.msg_iov->iov_len : (size_t)sent;
            message.msg_iov->iov_base = (char *)message.msg_iov->iov_base + part;
            message.msg_iov->iov_len -= part;
            sent -= (ssize_t)part;
            if (!message.msg_iov->iov_len) {
                message.msg_iov++;
                message.msg_iovlen--;
            }
        }
    }
    return 1;
}

static inline int wire_read(int fd, void *p, size_t n)
{
    while (n) {
        ssize_t got = recv(fd, p, n, MSG_WAITALL);
        if (got < 0 && errno == EINTR) continue;
        if (got <= 0) return 0;
        p = (char *)p + got;
        n -= (size_t)got;
    }
    return 1;
}

static inline int64_t wire_now_ns(void)
{
    struct timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    return (int64_t)now.tv_sec * 1000000000 + now.tv_nsec;
}

/* One frame in from a socket, waiting at most timeout_ms for it to start (-1: for ever): 1 when read, 0 when the
 * peer is gone or the stream broken, -1 on the timeout. */
static inline int wire_recv(int fd, uint32_t *kind, Wire *w, int timeout_ms)
{
    struct pollfd wait = {.fd = fd, .events = POLLIN};
    int ready;
    do ready = poll(&wait, 1, timeout_ms);
    while (ready < 0 && errno == EINTR);
    if (ready == 0) return -1;
    FrameHeader header;
    if (ready < 0 || !wire_read(fd, &header, sizeof header) || header.size > WIRE_MAX || header.size % 8) return 0;
    wire_clear(w);
    if (header.size > w->cap) {
        unsigned char *grown = realloc(w->data, header.size);
        if (!grown) return 0;
        w->data = grown;
        w->cap = header.size;
    }
    if (!wire_read(fd, w->data, header.size)) return 0;
    w->size = header.size;
    *kind = header.kind;
    return 1;
}

#endif
