/* The FMI functions of the loader that direct access serves (direct.c, the WRAPPED list of loader.c):
 * getReal/setReal (getFloat64/setFloat64) and doStep served directly where the slave gave its access and the
 * list is one of vector elements, else forwarded to pythonfmu's with pythonfmu's component; the status
 * queries of FMI 2.0 that doStep answers (and setupExperiment, which gives the last successful time before the
 * first step: the start time); the input and output derivatives; reset and free, which take the record along.
 */
#include "direct.h"
#include "fmi.h"
#include "forward.h"

#include <stdbool.h>

#define EXPORT __attribute__((visibility("default")))

#if HSI_FMI_VERSION == 2
typedef fmi2SetRealTYPE *SetReal;
typedef fmi2GetRealTYPE *GetReal;

void hsi_flush_log(HsiInstance *record) { ((SetReal)hsi_fwd_fmi2SetReal)(record->component, NULL, 0, NULL); }

EXPORT fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    HsiInstance *record = c;
    if (!record) return fmi2Error;
    return hsi_set(record, vr, nvr, value, nvr) ? fmi2OK
                                                 : ((SetReal)hsi_fwd_fmi2SetReal)(record->component, vr, nvr, value);
}

EXPORT fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    HsiInstance *record = c;
    int status;
    if (!record) return fmi2Error;
    return hsi_get(record, vr, nvr, value, nvr, &status)
               ? (fmi2Status)status : ((GetReal)hsi_fwd_fmi2GetReal)(record->component, vr, nvr, value);
}

EXPORT fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                              const fmi2Integer order[], const fmi2Real value[])
{
    HsiInstance *record = c;
    int status;
    if (!record) return fmi2Error;
    return hsi_rates(record, vr, nvr, order, value, &status)
               ? (fmi2Status)status
               : ((fmi2SetRealInputDerivativesTYPE *)hsi_fwd_fmi2SetRealInputDerivatives)(record->component, vr, nvr,
                                                                                         order, value);
}

EXPORT fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                               const fmi2Integer order[], fmi2Real value[])
{
    HsiInstance *record = c;
    int status;
    if (!record) return fmi2Error;
    return hsi_output_rates(record, vr, nvr, order, value, &status)
               ? (fmi2Status)status
               : ((fmi2GetRealOutputDerivativesTYPE *)hsi_fwd_fmi2GetRealOutputDerivatives)(record->component, vr, nvr,
                                                                                           order, value);
}

EXPORT fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolerance_defined, fmi2Real tolerance,
                                      fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop)
{
    HsiInstance *record = c;
    if (!record) return fmi2Error;
    record->start_time = record->last_successful_time = start;
    return ((fmi2SetupExperimentTYPE *)hsi_fwd_fmi2SetupExperiment)(record->component, tolerance_defined, tolerance,
                                                                    start, stop_defined, stop);
}

EXPORT fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set_state)
{
    HsiInstance *record = c;
    if (!record) return fmi2Error;
    if (record->access) return (fmi2Status)hsi_step(record, t, h);
    return ((fmi2DoStepTYPE *)hsi_fwd_fmi2DoStep)(record->component, t, h, no_set_state);
}

EXPORT fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Real *value)
{
    HsiInstance *record = c;
    if (!record) return fmi2Error;
    if (record->access && kind == fmi2LastSuccessfulTime) {
        *value = record->last_successful_time;
        return fmi2OK;
    }
    return ((fmi2GetRealStatusTYPE *)hsi_fwd_fmi2GetRealStatus)(record->component, kind, value);
}

EXPORT fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Boolean *value)
{
    HsiInstance *record = c;
    if (!record) return fmi2Error;
    if (record->access && kind == fmi2Terminated) {
        *value = record->terminated;
        return fmi2OK;
    }
    return ((fmi2GetBooleanStatusTYPE *)hsi_fwd_fmi2GetBooleanStatus)(record->component, kind, value);
}

EXPORT fmi2Status fmi2Reset(fmi2Component c)
{
    return c ? (fmi2Status)hsi_reset(c, (int (*)(void *))hsi_fwd_fmi2Reset) : fmi2Error;
}

EXPORT void fmi2FreeInstance(fmi2Component c) { hsi_free(c, (void (*)(void *))hsi_fwd_fmi2FreeInstance); }
#else
typedef fmi3SetFloat64TYPE *SetFloat64;
typedef fmi3GetFloat64TYPE *GetFloat64;
typedef fmi3DoStepTYPE *DoStep3;

void hsi_flush_log(HsiInstance *record) { ((SetFloat64)hsi_fwd_fmi3SetFloat64)(record->component, NULL, 0, NULL, 0); }

EXPORT fmi3Status fmi3SetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const fmi3Float64 value[],
                                 size_t nvalue)
{
    HsiInstance *record = c;
    if (!record) return fmi3Error;
    return hsi_set(record, vr, nvr, value, nvalue)
               ? fmi3OK : ((SetFloat64)hsi_fwd_fmi3SetFloat64)(record->component, vr, nvr, value, nvalue);
}

EXPORT fmi3Status fmi3GetFloat64(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3Float64 value[],
                                 size_t nvalue)
{
    HsiInstance *record = c;
    int status;
    if (!record) return fmi3Error;
    return hsi_get(record, vr, nvr, value, nvalue, &status)
               ? (fmi3Status)status : ((GetFloat64)hsi_fwd_fmi3GetFloat64)(record->component, vr, nvr, value, nvalue);
}

EXPORT fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean no_set_state,
                             fmi3Boolean *event_handling_needed, fmi3Boolean *terminate, fmi3Boolean *early_return,
                             fmi3Float64 *last_successful_time)
{
    HsiInstance *record = c;
    if (!record) return fmi3Error;
    if (!record->access)
        return ((DoStep3)hsi_fwd_fmi3DoStep)(record->component, t, h, no_set_state, event_handling_needed, terminate,
                                             early_return, last_successful_time);
    fmi3Status status = (fmi3Status)hsi_step(record, t, h);
    if (event_handling_needed) *event_handling_needed = false;
    if (terminate) *terminate = false;
    if (early_return) *early_return = false;
    if (last_successful_time) *last_successful_time = record->last_successful_time;
    return status;
}

EXPORT fmi3Status fmi3Reset(fmi3Instance c)
{
    return c ? (fmi3Status)hsi_reset(c, (int (*)(void *))hsi_fwd_fmi3Reset) : fmi3Error;
}

EXPORT void fmi3FreeInstance(fmi3Instance c) { hsi_free(c, (void (*)(void *))hsi_fwd_fmi3FreeInstance); }
#endif
