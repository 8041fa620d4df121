/* Starting and reaping an out-of-process worker (spawn.c), for remote_instance.c and remote.c. */
#ifndef HSI_SPAWN_H
#define HSI_SPAWN_H

#include <stddef.h>
#include <sys/types.h>

#include "channel.h"

/* A new channel (channel.h) and the worker on its other end, in a process group of its own, with no signal blocked
 * and the usual ones at their defaults: 1 with its pid, else 0 with why (the channel's socket, where it was made,
 * for the caller to close). */
int hsi_spawn_worker(Channel *channel, pid_t *pid, char *why, size_t size);

/* How the worker ended, in words, once it is reaped (waited for at most 5 s, then killed). */
void hsi_reap_worker(pid_t pid, char *out, size_t size);

#endif
