/* Starting an out-of-process worker and reaping it (spawn.h, for remote_instance.c): the recorded Python (or
 * HSI_COSIM_PYTHON's) running this same library through ctypes (worker.c), isolated (-I: no PYTHON* variable of
 * the host's reaches it), its socket and its shared memory (channel.h) as fds 3 and 4. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <signal.h>
#include <spawn.h>
#include <stdio.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include "python_record.h"
#include "spawn.h"

extern char **environ;

static const char worker_script[] = "import ctypes, site, sys\n"
                                    "for p in sys.argv[4:]: site.addsitedir(p)\n"
                                    "sys.exit(ctypes.CDLL(sys.argv[1]).hsi_worker_main(int(sys.argv[2]), "
                                    "int(sys.argv[3])))\n";

/* The environment the worker runs (the record's, or HSI_COSIM_PYTHON's): 1, else 0 with why. */
static int environment_of(Environment *env, char *why, size_t size)
{
    static pthread_mutex_t reading = PTHREAD_MUTEX_INITIALIZER; /* hsi_failure is one buffer */
    memset(env, 0, sizeof *env);
    pthread_mutex_lock(&reading);
    int found = hsi_read_own_record(env) && hsi_find_environment(env);
    snprintf(why, size, "%s", hsi_failure);
    hsi_failure[0] = '\0';
    pthread_mutex_unlock(&reading);
    return found;
}

/* An fd the worker gets as 3 or 4, moved above them first (dup2 onto itself would keep close-on-exec). */
static int above_four(int fd)
{
    if (fd < 0 || fd > 4) return fd;
    int moved = fcntl(fd, F_DUPFD_CLOEXEC, 5);
    close(fd);
    return moved;
}

/* posix_spawn of the worker: its socket as fd 3 and the shared memory as fd 4, in a process group of its own,
 * with no signal blocked and the usual ones at their defaults: 0, or the error. */
static int start(pid_t *pid, char *const argv[], int socket_fd, int memfd)
{
    posix_spawn_file_actions_t actions;
    posix_spawnattr_t attributes;
    sigset_t none, defaults;
    sigemptyset(&none);
    sigemptyset(&defaults);
    int reset[] = {SIGINT, SIGTERM, SIGHUP, SIGQUIT, SIGPIPE, SIGCHLD};
    for (size_t i = 0; i < sizeof reset / sizeof *reset; i++) sigaddset(&defaults, reset[i]);
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_adddup2(&actions, socket_fd, 3);
    posix_spawn_file_actions_adddup2(&actions, memfd, 4);
    posix_spawnattr_init(&attributes);
    posix_spawnattr_setflags(&attributes, POSIX_SPAWN_SETPGROUP | POSIX_SPAWN_SETSIGMASK | POSIX_SPAWN_SETSIGDEF);
    posix_spawnattr_setpgroup(&attributes, 0);
    posix_spawnattr_setsigmask(&attributes, &none);
    posix_spawnattr_setsigdefault(&attributes, &defaults);
    int failed = posix_spawn(pid, argv[0], &actions, &attributes, argv, environ);
    posix_spawn_file_actions_destroy(&actions);
    posix_spawnattr_destroy(&attributes);
    return failed;
}

int hsi_spawn_worker(Channel *channel, pid_t *pid, char *why, size_t size)
{
    Environment env;
    Dl_info info;
    if (!environment_of(&env, why, size)) return 0;
    int pair[2] = {-1, -1}, memfd = -1;
    if (!dladdr((void *)hsi_spawn_worker, &info) || !info.dli_fname ||
        socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, pair) != 0 || !channel_create(channel, pair[0], &memfd)) {
        snprintf(why, size, "no channel for the worker (%s)", strerror(errno));
        if (pair[0] >= 0) close(pair[0]), close(pair[1]);
        channel->fd = -1;
        return 0;
    }
    pair[1] = above_four(pair[1]);
    memfd = above_four(memfd);
    char *argv[5 + 2 + 8 + 1] = {env.executable, "-I", "-c", (char *)worker_script, (char *)info.dli_fname, "3", "4"};
    for (int i = 0; i < env.nsites; i++) argv[7 + i] = env.sites[i];
    int failed = pair[1] < 0 || memfd < 0 ? errno : start(pid, argv, pair[1], memfd);
    if (pair[1] >= 0) close(pair[1]);
    if (memfd >= 0) close(memfd);
    if (failed) snprintf(why, size, "cannot start the worker %s (%s)", env.executable, strerror(failed));
    return !failed; /* on a failure the caller closes the channel */
}

/* How the worker ended, in words (it is reaped: waited for at most 5 s, then killed). */
void hsi_reap_worker(pid_t pid, char *out, size_t size)
{
    int status = 0;
    pid_t done = 0;
    for (int i = 0; i < 500 && (done = waitpid(pid, &status, WNOHANG)) == 0; i++) usleep(10000);
    if (done == 0) {
        kill(pid, SIGKILL);
        done = waitpid(pid, &status, 0);
    }
    if (done != pid) snprintf(out, size, "ended (its exit status is not known: %s)", strerror(errno));
    else if (WIFSIGNALED(status))
        snprintf(out, size, "was killed by signal %d (%s)", WTERMSIG(status), strsignal(WTERMSIG(status)));
    else snprintf(out, size, "exited with status %d", WEXITSTATUS(status));
}
