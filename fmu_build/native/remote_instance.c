/* The life of an instance out of process (remote.h): its worker started (spawn.c) and asked to instantiate, the
 * registry of live instances (whose sockets a forked child closes: the parent's workers are not the child's),
 * and the free that ends the worker. The calls between are remote.c's. */
#define _GNU_SOURCE
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "remote.h"
#include "remote_link.h"
#include "remote_record.h"
#include "spawn.h"

static pthread_mutex_t registry_lock = PTHREAD_MUTEX_INITIALIZER;
static Remote *registry;
unsigned remote_generation;
static pthread_once_t fork_once = PTHREAD_ONCE_INIT;

/* In a forked child (one thread, the registry as the forking thread saw it): the parent's workers left alone. */
static void forked_child(void)
{
    remote_generation++;
    for (Remote *r = registry; r; r = r->next)
        if (r->channel.fd >= 0) {
            close(r->channel.fd);
            r->channel.fd = -1;
        }
}

static void watch_forks(void) { pthread_atfork(NULL, NULL, forked_child); }

/* The worker started, its channel in r->channel: 1, else 0 with the reason said. */
static int spawn(Remote *r)
{
    char why[MESSAGE];
    if (!hsi_spawn_worker(&r->channel, &r->pid, why, sizeof why)) {
        remote_say(r, HSI_ERROR, "out of process: %s", why);
        return 0;
    }
    snprintf(r->path, sizeof r->path, "out of process: worker pid %d (%s)", (int)r->pid, remote_reason());
    return 1;
}

static Remote *made(const char *name, void *environment)
{
    pthread_once(&fork_once, watch_forks);
    Remote *r = calloc(1, sizeof *r);
    if (!r) return NULL;
    r->channel.fd = -1;
    r->generation = remote_generation;
    r->environment = environment;
    snprintf(r->name, sizeof r->name, "%s", name ? name : "FMU");
    return r;
}

static void drop(Remote *r)
{
    if (r->channel.fd >= 0) close(r->channel.fd);
    channel_close(&r->channel);
    if (r->pid > 0 && !r->dead) {
        char how[200];
        hsi_reap_worker(r->pid, how, sizeof how);
    }
    remote_forget_lists(r);
    free(r->out.data);
    free(r->in.data);
    free(r->pending.data);
    free(r);
}

/* The instantiation request sent (its arguments in r->out): the instance, or NULL with the reason said. */
static void *started(Remote *r)
{
    if (spawn(r) && remote_transact(r, ID_INSTANTIATE) == HSI_OK) {
        pthread_mutex_lock(&registry_lock);
        r->next = registry;
        registry = r;
        pthread_mutex_unlock(&registry_lock);
        return r;
    }
    drop(r);
    return NULL;
}

void remote_free(void *c, int id)
{
    Remote *r = c;
    if (!r) return;
    pthread_mutex_lock(&registry_lock);
    for (Remote **p = &registry; *p; p = &(*p)->next)
        if (*p == r) {
            *p = r->next;
            break;
        }
    pthread_mutex_unlock(&registry_lock);
    if (r->generation == remote_generation && !r->dead) remote_call(r, id);
    drop(r);
}

#if HSI_FMI_VERSION == 2
static fmi2Component instantiate2(fmi2String name, fmi2Type type, fmi2String guid, fmi2String resources,
                                  const fmi2CallbackFunctions *callbacks, fmi2Boolean visible, fmi2Boolean logging)
{
    Remote *r = made(name, callbacks ? callbacks->componentEnvironment : NULL);
    if (!r) return NULL;
    r->logger = callbacks ? callbacks->logger : NULL;
    Wire *w = remote_request(r);
    put_string(w, name);
    put_u64(w, (uint64_t)type);
    put_string(w, guid);
    put_string(w, resources);
    put_u64(w, (uint64_t)visible);
    put_u64(w, (uint64_t)logging);
    return started(r);
}

void *hsi_remote_function(const char *name) { return !strcmp(name, "fmi2Instantiate") ? (void *)instantiate2 : NULL; }
#else
static fmi3Instance instantiate3(fmi3String name, fmi3String token, fmi3String resources, fmi3Boolean visible,
                                 fmi3Boolean logging, fmi3Boolean event_mode, fmi3Boolean early_return,
                                 const fmi3ValueReference required[], size_t nrequired,
                                 fmi3InstanceEnvironment environment, fmi3LogMessageCallback log,
                                 fmi3IntermediateUpdateCallback intermediate)
{
    (void)intermediate; /* not forwarded: our models make no intermediate updates (docs/fmus.md) */
    Remote *r = made(name, environment);
    if (!r) return NULL;
    r->logger = log;
    Wire *w = remote_request(r);
    put_string(w, name);
    put_string(w, token);
    put_string(w, resources);
    put_u64(w, (uint64_t)visible);
    put_u64(w, (uint64_t)logging);
    put_u64(w, (uint64_t)event_mode);
    put_u64(w, (uint64_t)early_return);
    put_array(w, required, nrequired * sizeof *required);
    return started(r);
}

void *hsi_remote_function(const char *name)
{
    return !strcmp(name, "fmi3InstantiateCoSimulation") ? (void *)instantiate3 : NULL;
}
#endif

const char *hsi_remote_path(void *component) { return ((Remote *)component)->path; }
