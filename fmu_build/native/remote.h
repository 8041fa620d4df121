/* The out-of-process mode (docs/fmus.md, "Out of process"): each instance's model runs in a worker process of
 * its own, the recorded Python running this same library in process (worker.c), and every FMI call is forwarded
 * to it over a socket pair (remote.c, the frames of wire.h). The host survives its worker: a crash, a kill or a
 * hang becomes a Fatal status with one line naming the instance and the cause.
 */
#ifndef HSI_REMOTE_H
#define HSI_REMOTE_H

/* 1 when this library's instances run out of process: HSI_COSIM_OUT_OF_PROCESS set (and not 0), and this
 * process is not itself a worker. */
int hsi_out_of_process(void);

/* 0 where HSI_COSIM_OUT_OF_PROCESS=0 forbids it (or in a worker): a host whose own Python cannot run the FMU is
 * then refused, as before the mode existed. */
int hsi_out_of_process_allowed(void);

/* Why the instances run out of process (the path each one's line names): HSI_COSIM_OUT_OF_PROCESS, or why not in
 * process. */
void hsi_remote_because(const char *why);

/* The forwarding pointers set to the remote functions (loader.c, in place of pythonfmu's). */
void hsi_remote_bind(void);

/* The remote instantiate function of that name (fmi2Instantiate, fmi3InstantiateCoSimulation, ...): its
 * component is the remote instance. */
void *hsi_remote_function(const char *name);

/* Which path serves a remote instance (the loader logs it at instantiation, where logging is on). */
const char *hsi_remote_path(void *component);

/* Set by hsi_worker_main: this process is a worker, whose instance runs in process. */
extern int hsi_serving;

#endif
