/* The FMI 3.0 functions out of process (remote.h): each packs its arguments into one request by its shape
 * (remote_shapes.c), and unpacks what the worker answers (worker3.c reads and writes the same words). Each is
 * checked against the standard's prototype: the bind assigns it to a pointer of the standard's type. */
#if HSI_FMI_VERSION == 3
#include <stdint.h>

#include "fmi.h"
#include "remote.h"
#include "remote_link.h"

#define VALUES(Type, T)                                                                                         \
    static fmi3Status r_fmi3Get##Type(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, T value[],    \
                                      size_t n)                                                                 \
    {                                                                                                           \
        return (fmi3Status)remote_get_values(c, ID_fmi3Get##Type, vr, nvr, value, n * sizeof(T));                      \
    }                                                                                                           \
    static fmi3Status r_fmi3Set##Type(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,               \
                                      const T value[], size_t n)                                                \
    {                                                                                                           \
        return (fmi3Status)remote_set_values(c, ID_fmi3Set##Type, vr, nvr, value, n * sizeof(T));                      \
    }
FMI3_VALUE_TYPES(VALUES)
#undef VALUES

#define PLAIN(name) \
    static fmi3Status r_##name(fmi3Instance c) { return (fmi3Status)remote_call(c, ID_##name); }
PLAIN(fmi3EnterConfigurationMode)
PLAIN(fmi3ExitConfigurationMode)
PLAIN(fmi3ExitInitializationMode)
PLAIN(fmi3EnterEventMode)
PLAIN(fmi3EnterStepMode)
PLAIN(fmi3Terminate)
PLAIN(fmi3Reset)
#undef PLAIN

static void r_fmi3FreeInstance(fmi3Instance c) { remote_free(c, ID_fmi3FreeInstance); }

static fmi3Status r_fmi3GetString(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, fmi3String value[],
                                  size_t n)
{
    return (fmi3Status)remote_get_strings(c, ID_fmi3GetString, vr, nvr, value, n);
}

static fmi3Status r_fmi3SetString(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3String value[], size_t n)
{
    return (fmi3Status)remote_set_strings(c, ID_fmi3SetString, vr, nvr, value, n);
}

static fmi3Status r_fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, size_t sizes[],
                                  fmi3Binary value[], size_t n)
{
    Wire *w = remote_request(c);
    put_array(w, vr, nvr * sizeof *vr);
    put_u64(w, n);
    int status = remote_transact(c, ID_fmi3GetBinary);
    Wire *in = remote_reply(c);
    for (size_t i = 0; status < HSI_ERROR && i < n; i++) value[i] = get_array(in, &sizes[i]);
    return (fmi3Status)(status < HSI_ERROR && in->bad ? HSI_ERROR : status);
}

static fmi3Status r_fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr, const size_t sizes[],
                                  const fmi3Binary value[], size_t n)
{
    Wire *w = remote_request(c);
    put_array(w, vr, nvr * sizeof *vr);
    put_u64(w, n);
    for (size_t i = 0; i < n; i++) put_array(w, value[i], sizes[i]);
    return (fmi3Status)remote_transact(c, ID_fmi3SetBinary);
}

static fmi3Status r_fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n, const fmi3String categories[])
{
    return (fmi3Status)remote_debug_logging(c, ID_fmi3SetDebugLogging, on, n, categories);
}

static fmi3Status r_fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolerance_defined, fmi3Float64 tolerance,
                                                fmi3Float64 start, fmi3Boolean stop_defined, fmi3Float64 stop)
{
    return (fmi3Status)remote_experiment(c, ID_fmi3EnterInitializationMode, tolerance_defined, tolerance, start,
                                  stop_defined, stop);
}

static fmi3Status r_fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean no_set_state,
                               fmi3Boolean *event_handling_needed, fmi3Boolean *terminate, fmi3Boolean *early_return,
                               fmi3Float64 *last_successful_time)
{
    Wire *w = remote_request(c);
    put_f64(w, t);
    put_f64(w, h);
    put_u64(w, (uint64_t)no_set_state);
    int status = remote_transact(c, ID_fmi3DoStep);
    Wire *in = remote_reply(c);
    uint64_t event = get_u64(in), stop = get_u64(in), early = get_u64(in);
    double last = get_f64(in);
    if (status != HSI_FATAL && !in->bad) { /* as the worker's doStep set them, on Discard and Error too */
        if (event_handling_needed) *event_handling_needed = event;
        if (terminate) *terminate = stop;
        if (early_return) *early_return = early;
        if (last_successful_time) *last_successful_time = last;
    }
    return (fmi3Status)status;
}

static fmi3Status r_fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *update_needed, fmi3Boolean *terminate,
                                             fmi3Boolean *nominals_changed, fmi3Boolean *values_changed,
                                             fmi3Boolean *next_event_defined, fmi3Float64 *next_event)
{
    int status = remote_call(c, ID_fmi3UpdateDiscreteStates);
    Wire *in = remote_reply(c);
    fmi3Boolean *flags[] = {update_needed, terminate, nominals_changed, values_changed, next_event_defined};
    for (int i = 0; i < 5; i++) {
        uint64_t word = get_u64(in);
        if (status < HSI_ERROR && flags[i]) *flags[i] = word;
    }
    double next = get_f64(in);
    if (status < HSI_ERROR && next_event) *next_event = next;
    return (fmi3Status)status;
}

REMOTE_FMU_STATES(fmi3Status, fmi3Instance, fmi3FMUState, fmi3Byte, fmi3GetFMUState, fmi3SetFMUState,
                  fmi3FreeFMUState, fmi3SerializedFMUStateSize, fmi3SerializeFMUState, fmi3DeserializeFMUState)

/* The directional and adjoint derivatives: the same words. */
static int derivative(fmi3Instance c, int id, const fmi3ValueReference unknowns[], size_t nu,
                      const fmi3ValueReference knowns[], size_t nk, const fmi3Float64 seed[], size_t nseed,
                      fmi3Float64 sensitivity[], size_t nsensitivity)
{
    Wire *w = remote_request(c);
    put_array(w, unknowns, nu * sizeof *unknowns);
    put_array(w, knowns, nk * sizeof *knowns);
    put_array(w, seed, nseed * sizeof *seed);
    put_u64(w, nsensitivity);
    return remote_take(c, remote_transact(c, id), sensitivity, nsensitivity * sizeof *sensitivity);
}

static fmi3Status r_fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference unknowns[], size_t nu,
                                                 const fmi3ValueReference knowns[], size_t nk, const fmi3Float64 seed[],
                                                 size_t nseed, fmi3Float64 sensitivity[], size_t nsensitivity)
{
    return (fmi3Status)derivative(c, ID_fmi3GetDirectionalDerivative, unknowns, nu, knowns, nk, seed, nseed,
                                  sensitivity, nsensitivity);
}

static fmi3Status r_fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference unknowns[], size_t nu,
                                             const fmi3ValueReference knowns[], size_t nk, const fmi3Float64 seed[],
                                             size_t nseed, fmi3Float64 sensitivity[], size_t nsensitivity)
{
    return (fmi3Status)derivative(c, ID_fmi3GetAdjointDerivative, unknowns, nu, knowns, nk, seed, nseed,
                                  sensitivity, nsensitivity);
}

static fmi3Status r_fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                             const fmi3Int32 orders[], fmi3Float64 value[], size_t n)
{
    Wire *w = remote_request(c);
    put_array(w, vr, nvr * sizeof *vr);
    put_array(w, orders, nvr * sizeof *orders);
    put_u64(w, n);
    return (fmi3Status)remote_take(c, remote_transact(c, ID_fmi3GetOutputDerivatives), value, n * sizeof *value);
}

static fmi3Status r_fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference vr, size_t *n)
{
    put_u64(remote_request(c), vr);
    int status = remote_transact(c, ID_fmi3GetNumberOfVariableDependencies);
    uint64_t word = get_u64(remote_reply(c));
    if (status < HSI_ERROR) *n = (size_t)word;
    return (fmi3Status)status;
}

static fmi3Status r_fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference dependent,
                                                size_t dependent_elements[], fmi3ValueReference independents[],
                                                size_t independent_elements[], fmi3DependencyKind kinds[], size_t n)
{
    Wire *w = remote_request(c);
    put_u64(w, dependent);
    put_u64(w, n);
    int status = remote_transact(c, ID_fmi3GetVariableDependencies);
    status = remote_take(c, status, dependent_elements, n * sizeof *dependent_elements);
    status = remote_take(c, status, independents, n * sizeof *independents);
    status = remote_take(c, status, independent_elements, n * sizeof *independent_elements);
    return (fmi3Status)remote_take(c, status, kinds, n * sizeof *kinds);
}

#define REFUSED(name) static fmi3Status r_##name(fmi3Instance c) { return (fmi3Status)remote_refuse(c, ID_##name); }
NOT_OUT_OF_PROCESS(REFUSED)
#undef REFUSED

void hsi_remote_bind(void)
{
    SERVED_OUT_OF_PROCESS(REMOTE_BIND)
    WRAPPED(REMOTE_BIND)
#define BIND_REFUSED(name) hsi_fwd_##name = (void *)r_##name;
    NOT_OUT_OF_PROCESS(BIND_REFUSED)
#undef BIND_REFUSED
}
#endif
