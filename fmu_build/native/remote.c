/* The host's half of the out-of-process mode (remote.h): each instance a worker process, every FMI call a
 * request and its reply on the instance's channel (channel.h; the words of wire.h, packed by remote_fmi2.c and
 * remote_fmi3.c), the worker's log lines passed to the host's logger as they come. A Real set of a list the worker
 * served directly before is answered OK at once and sent with the next request (wire.h, deferred sets): a step's
 * set, doStep and get are then two hand-overs, not three.
 *
 * The worker is the recorded Python (resources/python_environment.txt, or HSI_COSIM_PYTHON's) running this same
 * library (worker.c), started by remote_instance.c in a process group of its own (a terminal's Ctrl-C is the host's
 * to handle). It ends when the instance is freed, or when its socket closes: with the host, whatever way the host
 * ends. A call waits HSI_COSIM_WORKER_TIMEOUT seconds (default 120) for its answer; then the worker is killed and
 * the instance lost. A forked child of the host does not touch its parent's workers (their sockets closed in the
 * child).
 */
#define _GNU_SOURCE
#include <pthread.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>
#include <unistd.h>

#include "remote.h"
#include "remote_link.h"
#include "remote_record.h"
#include "spawn.h"

int hsi_serving;

static const char *setting(void)
{
    const char *text = getenv("HSI_COSIM_OUT_OF_PROCESS");
    return text ? text : "";
}

int hsi_out_of_process(void) { return !hsi_serving && *setting() && strcmp(setting(), "0") != 0; }

int hsi_out_of_process_allowed(void) { return !hsi_serving && strcmp(setting(), "0") != 0; }

static char reason[MESSAGE] = "HSI_COSIM_OUT_OF_PROCESS=1";

void hsi_remote_because(const char *why) { snprintf(reason, sizeof reason, "%s", why); }

const char *remote_reason(void) { return reason; }

#define NAME_OF(name) #name,
static const char *const function_names[] = {FORWARDED(NAME_OF) WRAPPED(NAME_OF) "instantiation"};
#undef NAME_OF

/* The Real lists the worker served directly (remote_set_reals defers their sets). */
void remote_forget_lists(Remote *r)
{
    for (int i = 0; i < KNOWN_LISTS; i++) {
        free(r->direct[i].vr);
        r->direct[i].vr = NULL;
    }
}

static int known_list(const Remote *r, const unsigned *vr, size_t nvr)
{
    for (int i = 0; i < KNOWN_LISTS; i++)
        if (r->direct[i].vr && r->direct[i].nvr == nvr && !memcmp(r->direct[i].vr, vr, nvr * sizeof *vr)) return 1;
    return 0;
}

static void remember_list(Remote *r, const unsigned *vr, size_t nvr)
{
    unsigned k = r->next_known++ % KNOWN_LISTS;
    free(r->direct[k].vr);
    r->direct[k].vr = malloc(nvr ? nvr * sizeof *vr : 1);
    r->direct[k].nvr = nvr;
    if (r->direct[k].vr && nvr) memcpy(r->direct[k].vr, vr, nvr * sizeof *vr);
}

/* One line to the host's logger (to stderr where it has none). */
void remote_say(Remote *r, int status, const char *format, ...)
{
    char text[MESSAGE], escaped[2 * MESSAGE];
    va_list args;
    va_start(args, format);
    vsnprintf(text, sizeof text, format, args);
    va_end(args);
    const char *category = status >= HSI_FATAL ? "logStatusFatal" : "logStatusError";
    if (!r->logger) {
        fprintf(stderr, "%s: %s\n", r->name, text);
        return;
    }
#if HSI_FMI_VERSION == 2
    size_t j = 0;
    for (const char *p = text; *p && j + 2 < sizeof escaped; p++) {
        escaped[j++] = *p;
        if (*p == '%') escaped[j++] = '%'; /* the FMI 2.0 logger reads its message as a format */
    }
    escaped[j] = '\0';
    r->logger(r->environment, r->name, (fmi2Status)status, category, escaped);
#else
    (void)escaped;
    r->logger(r->environment, (fmi3Status)status, category, text);
#endif
}

/* How long a call polls for its answer before it sleeps (HSI_COSIM_WORKER_SPIN, microseconds; default 50; the
 * worker polls as long for the next request where the host sent it that soon the last time). */
static int64_t spin_ns(void)
{
    const char *setting = getenv("HSI_COSIM_WORKER_SPIN");
    double us = setting && *setting ? strtod(setting, NULL) : 50.0;
    return us > 0 && us < 1e6 ? (int64_t)(us * 1000) : 0;
}

static int timeout_ms(void)
{
    const char *setting = getenv("HSI_COSIM_WORKER_TIMEOUT");
    double seconds = setting && *setting ? strtod(setting, NULL) : 120.0;
    return seconds > 0 && seconds < 2e6 ? (int)(seconds * 1000) : 120000;
}

/* The worker is gone (or killed after the timeout): the instance lost, said once. */
static int lost(Remote *r, const char *function, int timed_out)
{
    char how[200];
    if (timed_out) kill(r->pid, SIGKILL);
    hsi_reap_worker(r->pid, how, sizeof how);
    r->dead = 1;
    remote_forget_lists(r);
    close(r->channel.fd);
    r->channel.fd = -1;
    if (timed_out)
        remote_say(r, HSI_FATAL,
                   "out of process: the model's worker (pid %d) did not answer %s within %g s and was killed",
                   (int)r->pid, function, timeout_ms() / 1000.0);
    else
        remote_say(r, HSI_FATAL, "out of process: the model's worker (pid %d) %s during %s", (int)r->pid, how,
                   function);
    return HSI_FATAL;
}

static void pass_log(void *context, Wire *line)
{
    Remote *r = context;
    int status = (int)get_u64(line);
    const char *category = get_string(line), *message = get_string(line);
    if (line->bad || !r->logger) return;
#if HSI_FMI_VERSION == 2
    r->logger(r->environment, r->name, (fmi2Status)status, category, message); /* as pythonfmu gave it */
#else
    r->logger(r->environment, (fmi3Status)status, category, message);
#endif
}

/* The request emptied, the deferred sets first in it. */
Wire *remote_request(void *c)
{
    Remote *r = c;
    wire_clear(&r->out);
    if (r->deferred) {
        put_u64(&r->out, r->deferred);
        wire_put(&r->out, r->pending.data, r->pending.size);
        r->out.bad |= r->pending.bad;
    }
    return &r->out;
}

/* The request in r->out sent, its log lines passed on, its reply in r->in (read past its status): the status. */
int remote_transact(void *c, int id)
{
    Remote *r = c;
    const char *function = function_names[id];
    uint32_t kind = (uint32_t)id | (r->deferred ? DEFERRED_SETS : 0); /* the sets are in r->out already */
    r->deferred = 0;
    wire_clear(&r->pending);
    if (r->generation != remote_generation) {
        remote_say(r, HSI_ERROR,
                   "out of process: %s refused: this instance's worker belongs to the process that forked this one",
                   function);
        return HSI_ERROR;
    }
    if (r->dead) return HSI_FATAL;
    if (r->out.bad) {
        remote_say(r, HSI_ERROR, "out of process: %s refused: its arguments do not fit in a request", function);
        return HSI_ERROR;
    }
    if (!channel_request(&r->channel, kind, &r->out)) {
        remote_say(r, HSI_ERROR, "out of process: %s refused: its arguments are larger than %u bytes", function,
                   WIRE_MAX);
        return HSI_ERROR;
    }
    int got = channel_reply(&r->channel, &r->in, timeout_ms(), spin_ns(), pass_log, r);
    if (got <= 0) return lost(r, function, got < 0);
    int status = (int)get_u64(&r->in);
    if (r->in.bad || status < HSI_OK || status > HSI_FATAL) return lost(r, function, 0);
    if (status != HSI_OK || id == ID_RESET) remote_forget_lists(r); /* a new slave, or one in trouble: ask again */
    return status;
}

/* A Real set: deferred where the worker served its list directly before (its answer is then OK, and nothing is
 * logged), else sent, and its list remembered where the reply says the worker served it directly. */
int remote_set_reals(void *c, int id, const unsigned *vr, size_t nvr, const void *in, size_t size)
{
    Remote *r = c;
    int known = known_list(r, vr, nvr);
    if (known && !r->dead && r->generation == remote_generation && r->deferred < DEFERRED_MAX &&
        r->pending.size + nvr * sizeof *vr + size < WIRE_MAX / 2) {
        put_u64(&r->pending, (uint64_t)id);
        put_array(&r->pending, vr, nvr * sizeof *vr);
        put_array(&r->pending, in, size);
        r->deferred++; /* out of memory: the pending words are bad, and the next request is refused */
        return HSI_OK;
    }
    int status = remote_send_values(c, id, vr, nvr, in, size);
    if (!known && status == HSI_OK && get_u64(&r->in) == 1 && !r->in.bad) remember_list(r, vr, nvr);
    return status;
}

/* An array of the reply copied out when it has the size asked for (else the stream is broken: Error). */
int remote_take(void *c, int status, void *out, size_t size)
{
    Remote *r = c;
    size_t n;
    const void *p = get_array(&r->in, &n);
    if (status >= HSI_ERROR) return status;
    if (!p || n != size) return HSI_ERROR;
    if (size) memcpy(out, p, size);
    return status;
}

int remote_refuse(void *c, int id)
{
    remote_say(c, HSI_ERROR, "out of process: %s is not served (our models have no clocks and no Model Exchange)",
               function_names[id]);
    return HSI_ERROR;
}

int remote_call(void *c, int id) { return remote_request(c), remote_transact(c, id); }

Wire *remote_reply(void *c) { return &((Remote *)c)->in; }
