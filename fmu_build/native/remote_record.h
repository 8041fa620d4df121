/* The host's record of an instance out of process, shared by remote.c (its calls) and remote_instance.c (its
 * worker's start, the registry of instances, the fork watch, its free). */
#ifndef HSI_REMOTE_RECORD_H
#define HSI_REMOTE_RECORD_H

#include <sys/types.h>

#include "channel.h"
#include "fmi.h"
#include "python_env.h"

#define KNOWN_LISTS 8    /* Real set lists remembered as served directly: a doStep's inputs come in a few */
#define DEFERRED_MAX 64  /* sets a request may carry; past it a set is sent on its own (with those before it) */

typedef struct Remote {
    Channel channel; /* its socket's fd -1 once closed */
    int dead;
    pid_t pid;
    unsigned generation; /* of the process that made it: a forked child's is another */
    char name[256];
    void *environment; /* the host's, for its logger */
#if HSI_FMI_VERSION == 2
    fmi2CallbackLogger logger;
#else
    fmi3LogMessageCallback logger;
#endif
    Wire out, in; /* the request, and the reply (whose strings and binaries the host reads until its next call) */
    Wire pending; /* the deferred sets (wire.h), carried by the next request */
    size_t deferred;
    struct {
        unsigned *vr;
        size_t nvr;
    } direct[KNOWN_LISTS]; /* Real lists the worker served directly, the newest KNOWN_LISTS */
    unsigned next_known;
    char path[MESSAGE + 64];
    struct Remote *next; /* in the registry */
} Remote;

/* The fork generation of this process (a forked child's is another): a record of another refuses its calls. */
extern unsigned remote_generation;

/* One line to the host's logger (to stderr where it has none). */
void remote_say(Remote *r, int status, const char *format, ...) __attribute__((format(printf, 3, 4)));

/* Why the instances run out of process (for the path line). */
const char *remote_reason(void);

/* The lists remembered for deferred sets, forgotten (their memory freed). */
void remote_forget_lists(Remote *r);

#endif
