/* A native program on libcosim's C API (libcosimc, as shipped in the libcosimpy wheel), with no Python in
 * it (tests/test_native.py): runs an OSP system for STEPS fixed steps and prints, after each step, the
 * Real variables asked for, read with libcosim's last-value observer (full double precision, %.17g).
 *
 * usage: cosim_host OSP_SYSTEM_STRUCTURE_XML STEPS SLAVE:VR [SLAVE:VR ...]
 *
 * The few declarations below are those of libcosimc's cosim.h that this program uses.
 */
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct cosim_execution_s cosim_execution;
typedef struct cosim_observer_s cosim_observer;
typedef struct {
    char name[1024]; /* SLAVE_NAME_MAX_SIZE */
    int index;
} cosim_slave_info;

cosim_execution *cosim_osp_config_execution_create(const char *config_path, bool start_time_defined, int64_t start);
size_t cosim_execution_get_num_slaves(cosim_execution *execution);
int cosim_execution_get_slave_infos(cosim_execution *execution, cosim_slave_info infos[], size_t n);
cosim_observer *cosim_last_value_observer_create(void);
int cosim_execution_add_observer(cosim_execution *execution, cosim_observer *observer);
int cosim_execution_step(cosim_execution *execution, size_t steps);
int cosim_observer_slave_get_real(cosim_observer *observer, int slave, const uint32_t vrs[], size_t n, double out[]);
int cosim_execution_destroy(cosim_execution *execution);
int cosim_observer_destroy(cosim_observer *observer);
const char *cosim_last_error_message(void);
int cosim_log_setup_simple_console_logging(void);
void cosim_log_set_output_level(int level);

#define MAX_SIGNALS 64

int main(int argc, char **argv)
{
    if (argc < 4 || argc - 3 > MAX_SIGNALS) {
        fprintf(stderr, "usage: cosim_host OSP_SYSTEM_STRUCTURE_XML STEPS SLAVE:VR ...\n");
        return 2;
    }
    cosim_log_setup_simple_console_logging();
    cosim_log_set_output_level(3 /* warning */);
    cosim_execution *execution = cosim_osp_config_execution_create(argv[1], false, 0);
    if (!execution) {
        fprintf(stderr, "cosim_osp_config_execution_create: %s\n", cosim_last_error_message());
        return 1;
    }
    size_t nslaves = cosim_execution_get_num_slaves(execution);
    cosim_slave_info *infos = calloc(nslaves, sizeof *infos);
    cosim_execution_get_slave_infos(execution, infos, nslaves);
    int nsignals = argc - 3, slave[MAX_SIGNALS];
    uint32_t vr[MAX_SIGNALS];
    for (int i = 0; i < nsignals; i++) {
        char *colon = strchr(argv[3 + i], ':');
        if (!colon) { fprintf(stderr, "expected SLAVE:VR, got %s\n", argv[3 + i]); return 2; }
        *colon = '\0';
        slave[i] = -1;
        for (size_t s = 0; s < nslaves; s++)
            if (!strcmp(infos[s].name, argv[3 + i])) slave[i] = infos[s].index;
        if (slave[i] < 0) { fprintf(stderr, "no simulator %s\n", argv[3 + i]); return 2; }
        vr[i] = (uint32_t)strtoul(colon + 1, NULL, 10);
    }
    cosim_observer *observer = cosim_last_value_observer_create();
    cosim_execution_add_observer(execution, observer);
    long steps = atol(argv[2]);
    for (long k = 0; k < steps; k++) {
        if (cosim_execution_step(execution, 1) != 0) {
            fprintf(stderr, "cosim_execution_step %ld: %s\n", k, cosim_last_error_message());
            return 1;
        }
        for (int i = 0; i < nsignals; i++) {
            double value;
            cosim_observer_slave_get_real(observer, slave[i], &vr[i], 1, &value);
            printf(i ? " %.17g" : "%.17g", value);
        }
        putchar('\n');
    }
    cosim_execution_destroy(execution);
    cosim_observer_destroy(observer);
    free(infos);
    return 0;
}
