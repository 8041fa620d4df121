/* The FMI functions of the loader that direct access serves (direct.c, the WRAPPED list of loader.c):
 * getReal/setReal (getFloat64/setFloat64) and doStep served directly where the slave gave its access and the
 * list is one of vector elements, else forwarded to pythonfmu's with pythonfmu's component; the status
 * queries of FMI 2.0 that doStep answers (and setupExperiment, which gives the last successful time before the
 * first step: the start time); the input and output derivatives; reset and free, which take the record along.
 */
#include "direct.h"

#include <stdbool.h>

#define EXPORT __attribute__((visibility("default")))

#if HSI_FMI_VERSION == 2
typedef int (*SetReal)(void *, const unsigned *, size_t, const double *);
typedef int (*GetReal)(void *, const unsigned *, size_t, double *);
extern void *hsi_fwd_fmi2SetReal, *hsi_fwd_fmi2GetReal, *hsi_fwd_fmi2DoStep, *hsi_fwd_fmi2GetRealStatus,
    *hsi_fwd_fmi2GetBooleanStatus, *hsi_fwd_fmi2Reset, *hsi_fwd_fmi2FreeInstance, *hsi_fwd_fmi2SetRealInputDerivatives,
    *hsi_fwd_fmi2SetupExperiment, *hsi_fwd_fmi2GetRealOutputDerivatives;

void hsi_flush_log(HsiInstance *in) { ((SetReal)hsi_fwd_fmi2SetReal)(in->component, NULL, 0, NULL); }

EXPORT int fmi2SetReal(void *c, const unsigned *vr, size_t nvr, const double *value)
{
    HsiInstance *in = c;
    if (!in) return ERROR;
    return hsi_set(in, vr, nvr, value, nvr) ? OK : ((SetReal)hsi_fwd_fmi2SetReal)(in->component, vr, nvr, value);
}

EXPORT int fmi2GetReal(void *c, const unsigned *vr, size_t nvr, double *value)
{
    HsiInstance *in = c;
    int status;
    if (!in) return ERROR;
    return hsi_get(in, vr, nvr, value, nvr, &status)
               ? status : ((GetReal)hsi_fwd_fmi2GetReal)(in->component, vr, nvr, value);
}

EXPORT int fmi2SetRealInputDerivatives(void *c, const unsigned *vr, size_t nvr, const int *order, const double *value)
{
    HsiInstance *in = c;
    int status;
    if (!in) return ERROR;
    return hsi_rates(in, vr, nvr, order, value, &status)
               ? status
               : ((int (*)(void *, const unsigned *, size_t, const int *, const double *))
                      hsi_fwd_fmi2SetRealInputDerivatives)(in->component, vr, nvr, order, value);
}

EXPORT int fmi2GetRealOutputDerivatives(void *c, const unsigned *vr, size_t nvr, const int *order, double *value)
{
    HsiInstance *in = c;
    int status;
    if (!in) return ERROR;
    return hsi_output_rates(in, vr, nvr, order, value, &status)
               ? status
               : ((int (*)(void *, const unsigned *, size_t, const int *, double *))
                      hsi_fwd_fmi2GetRealOutputDerivatives)(in->component, vr, nvr, order, value);
}

EXPORT int fmi2SetupExperiment(void *c, int tolerance_defined, double tolerance, double start, int stop_defined,
                               double stop)
{
    HsiInstance *in = c;
    if (!in) return ERROR;
    in->start_time = in->last_successful_time = start;
    return ((int (*)(void *, int, double, double, int, double))hsi_fwd_fmi2SetupExperiment)(
        in->component, tolerance_defined, tolerance, start, stop_defined, stop);
}

EXPORT int fmi2DoStep(void *c, double t, double h, int no_set_state)
{
    HsiInstance *in = c;
    if (!in) return ERROR;
    if (in->access) return hsi_step(in, t, h);
    return ((int (*)(void *, double, double, int))hsi_fwd_fmi2DoStep)(in->component, t, h, no_set_state);
}

EXPORT int fmi2GetRealStatus(void *c, int kind, double *value)
{
    HsiInstance *in = c;
    if (!in) return ERROR;
    if (in->access && kind == 2 /* fmi2LastSuccessfulTime */) {
        *value = in->last_successful_time;
        return OK;
    }
    return ((int (*)(void *, int, double *))hsi_fwd_fmi2GetRealStatus)(in->component, kind, value);
}

EXPORT int fmi2GetBooleanStatus(void *c, int kind, int *value)
{
    HsiInstance *in = c;
    if (!in) return ERROR;
    if (in->access && kind == 3 /* fmi2Terminated */) {
        *value = in->terminated;
        return OK;
    }
    return ((int (*)(void *, int, int *))hsi_fwd_fmi2GetBooleanStatus)(in->component, kind, value);
}

EXPORT int fmi2Reset(void *c) { return c ? hsi_reset(c, (int (*)(void *))hsi_fwd_fmi2Reset) : ERROR; }

EXPORT void fmi2FreeInstance(void *c) { hsi_free(c, (void (*)(void *))hsi_fwd_fmi2FreeInstance); }
#else
typedef int (*SetFloat64)(void *, const unsigned *, size_t, const double *, size_t);
typedef int (*GetFloat64)(void *, const unsigned *, size_t, double *, size_t);
typedef int (*DoStep3)(void *, double, double, bool, bool *, bool *, bool *, double *);
extern void *hsi_fwd_fmi3SetFloat64, *hsi_fwd_fmi3GetFloat64, *hsi_fwd_fmi3DoStep, *hsi_fwd_fmi3Reset,
    *hsi_fwd_fmi3FreeInstance;

void hsi_flush_log(HsiInstance *in) { ((SetFloat64)hsi_fwd_fmi3SetFloat64)(in->component, NULL, 0, NULL, 0); }

EXPORT int fmi3SetFloat64(void *c, const unsigned *vr, size_t nvr, const double *value, size_t nvalue)
{
    HsiInstance *in = c;
    if (!in) return ERROR;
    return hsi_set(in, vr, nvr, value, nvalue)
               ? OK : ((SetFloat64)hsi_fwd_fmi3SetFloat64)(in->component, vr, nvr, value, nvalue);
}

EXPORT int fmi3GetFloat64(void *c, const unsigned *vr, size_t nvr, double *value, size_t nvalue)
{
    HsiInstance *in = c;
    int status;
    if (!in) return ERROR;
    return hsi_get(in, vr, nvr, value, nvalue, &status)
               ? status : ((GetFloat64)hsi_fwd_fmi3GetFloat64)(in->component, vr, nvr, value, nvalue);
}

EXPORT int fmi3DoStep(void *c, double t, double h, bool no_set_state, bool *event_handling_needed,
                      bool *terminate, bool *early_return, double *last_successful_time)
{
    HsiInstance *in = c;
    if (!in) return ERROR;
    if (!in->access)
        return ((DoStep3)hsi_fwd_fmi3DoStep)(in->component, t, h, no_set_state, event_handling_needed, terminate,
                                             early_return, last_successful_time);
    int status = hsi_step(in, t, h);
    if (event_handling_needed) *event_handling_needed = false;
    if (terminate) *terminate = false;
    if (early_return) *early_return = false;
    if (last_successful_time) *last_successful_time = in->last_successful_time;
    return status;
}

EXPORT int fmi3Reset(void *c) { return c ? hsi_reset(c, (int (*)(void *))hsi_fwd_fmi3Reset) : ERROR; }

EXPORT void fmi3FreeInstance(void *c) { hsi_free(c, (void (*)(void *))hsi_fwd_fmi3FreeInstance); }
#endif
