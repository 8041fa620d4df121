/* The FMI 2.0 functions out of process (remote.h): each packs its arguments into one request by its shape
 * (remote_shapes.c), and unpacks what the worker answers (worker2.c reads and writes the same words). Each is
 * checked against the standard's prototype: the bind assigns it to a pointer of the standard's type. */
#if HSI_FMI_VERSION == 2
#include <stdint.h>

#include "fmi.h"
#include "remote.h"
#include "remote_link.h"

#define VALUES(Type, T)                                                                                         \
    static fmi2Status r_fmi2Get##Type(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, T value[])   \
    {                                                                                                           \
        return (fmi2Status)remote_get_values(c, ID_fmi2Get##Type, vr, nvr, value, nvr * sizeof(T));                    \
    }                                                                                                           \
    static fmi2Status r_fmi2Set##Type(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,              \
                                      const T value[])                                                          \
    {                                                                                                           \
        return (fmi2Status)remote_set_values(c, ID_fmi2Set##Type, vr, nvr, value, nvr * sizeof(T));                    \
    }
VALUES(Real, fmi2Real)
VALUES(Integer, fmi2Integer)
VALUES(Boolean, fmi2Boolean)
#undef VALUES

#define PLAIN(name) \
    static fmi2Status r_##name(fmi2Component c) { return (fmi2Status)remote_call(c, ID_##name); }
PLAIN(fmi2EnterInitializationMode)
PLAIN(fmi2ExitInitializationMode)
PLAIN(fmi2Terminate)
PLAIN(fmi2Reset)
PLAIN(fmi2CancelStep)
#undef PLAIN

static void r_fmi2FreeInstance(fmi2Component c) { remote_free(c, ID_fmi2FreeInstance); }

static fmi2Status r_fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    return (fmi2Status)remote_get_strings(c, ID_fmi2GetString, vr, nvr, value, nvr);
}

static fmi2Status r_fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    return (fmi2Status)remote_set_strings(c, ID_fmi2SetString, vr, nvr, value, nvr);
}

static fmi2Status r_fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String categories[])
{
    return (fmi2Status)remote_debug_logging(c, ID_fmi2SetDebugLogging, on, n, categories);
}

static fmi2Status r_fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolerance_defined, fmi2Real tolerance,
                                        fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop)
{
    return (fmi2Status)remote_experiment(c, ID_fmi2SetupExperiment, tolerance_defined, tolerance, start, stop_defined,
                                         stop);
}

static fmi2Status r_fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set_state)
{
    Wire *w = remote_request(c);
    put_f64(w, t);
    put_f64(w, h);
    put_u64(w, (uint64_t)no_set_state);
    return (fmi2Status)remote_transact(c, ID_fmi2DoStep);
}

/* The status queries: the kind asked, one word answered (a string in the reply, read until the next call). */
static int status_of(fmi2Component c, int id, fmi2StatusKind kind)
{
    put_u64(remote_request(c), (uint64_t)kind);
    return remote_transact(c, id);
}

/* Each query's one word, the value where the status is below Error. */
#define QUERY(Name, T, word_of)                                                              \
    static fmi2Status r_fmi2Get##Name(fmi2Component c, const fmi2StatusKind kind, T *value) \
    {                                                                                        \
        int status = status_of(c, ID_fmi2Get##Name, kind);                                   \
        T word = (T)word_of(remote_reply(c));                                                \
        if (status < HSI_ERROR) *value = word;                                               \
        return (fmi2Status)status;                                                           \
    }
QUERY(Status, fmi2Status, get_u64)
QUERY(RealStatus, fmi2Real, get_f64)
QUERY(IntegerStatus, fmi2Integer, get_u64)
QUERY(BooleanStatus, fmi2Boolean, get_u64)
QUERY(StringStatus, fmi2String, get_string)
#undef QUERY

REMOTE_FMU_STATES(fmi2Status, fmi2Component, fmi2FMUstate, fmi2Byte, fmi2GetFMUstate, fmi2SetFMUstate,
                  fmi2FreeFMUstate, fmi2SerializedFMUstateSize, fmi2SerializeFMUstate, fmi2DeSerializeFMUstate)

static fmi2Status r_fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference unknowns[], size_t nu,
                                                 const fmi2ValueReference knowns[], size_t nk, const fmi2Real seed[],
                                                 fmi2Real sensitivity[])
{
    Wire *w = remote_request(c);
    put_array(w, unknowns, nu * sizeof *unknowns);
    put_array(w, knowns, nk * sizeof *knowns);
    put_array(w, seed, nk * sizeof *seed);
    return (fmi2Status)remote_take(c, remote_transact(c, ID_fmi2GetDirectionalDerivative), sensitivity,
                                   nu * sizeof *sensitivity);
}

static fmi2Status r_fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                const fmi2Integer order[], const fmi2Real value[])
{
    Wire *w = remote_request(c);
    put_array(w, vr, nvr * sizeof *vr);
    put_array(w, order, nvr * sizeof *order);
    put_array(w, value, nvr * sizeof *value);
    return (fmi2Status)remote_transact(c, ID_fmi2SetRealInputDerivatives);
}

static fmi2Status r_fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                                 const fmi2Integer order[], fmi2Real value[])
{
    Wire *w = remote_request(c);
    put_array(w, vr, nvr * sizeof *vr);
    put_array(w, order, nvr * sizeof *order);
    put_u64(w, nvr * sizeof *value);
    return (fmi2Status)remote_take(c, remote_transact(c, ID_fmi2GetRealOutputDerivatives), value,
                                   nvr * sizeof *value);
}


void hsi_remote_bind(void)
{
    SERVED_OUT_OF_PROCESS(REMOTE_BIND)
    WRAPPED(REMOTE_BIND)
}
#endif
