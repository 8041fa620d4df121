/* The worker's FMI 2.0 calls (worker.h): each request unpacked in the words remote_fmi2.c packs, the call made
 * on the instance in process, its answer packed. */
#if HSI_FMI_VERSION == 2
#include <stdint.h>
#include <stdlib.h>

#include "fmi.h"
#include "worker.h"

static void logger(fmi2ComponentEnvironment environment, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    (void)environment;
    (void)name;
    worker_log((int)status, category, message);
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL}; /* pythonfmu keeps the pointer */

int worker_instantiate(Wire *in)
{
    const char *name = get_string(in);
    fmi2Type type = (fmi2Type)get_u64(in);
    const char *guid = get_string(in), *resources = get_string(in);
    fmi2Boolean visible = (fmi2Boolean)get_u64(in), logging = (fmi2Boolean)get_u64(in);
    if (in->bad) return HSI_ERROR;
    worker_instance = fmi2Instantiate(name, type, guid, resources, &callbacks, visible, logging);
    return worker_instance ? HSI_OK : HSI_ERROR;
}

void worker_free(void)
{
    fmi2FreeInstance(worker_instance);
    worker_instance = NULL;
}

/* The calls on a valueReference list (first in their request); -1 for another call. */
static int serve_values(uint32_t kind, Wire *in, Wire *out)
{
    fmi2Component c = worker_instance;
    size_t nvr = 0, n = 0, nk = 0;
    const unsigned *vr = NULL;
    switch (kind) {
#define WITH_LIST(name) case ID_##name:
        WITH_LIST(fmi2GetReal) WITH_LIST(fmi2SetReal) WITH_LIST(fmi2GetInteger) WITH_LIST(fmi2SetInteger)
        WITH_LIST(fmi2GetBoolean) WITH_LIST(fmi2SetBoolean) WITH_LIST(fmi2GetString) WITH_LIST(fmi2SetString)
        WITH_LIST(fmi2SetRealInputDerivatives) WITH_LIST(fmi2GetRealOutputDerivatives)
        WITH_LIST(fmi2GetDirectionalDerivative)
#undef WITH_LIST
        vr = worker_vrs(in, &nvr);
        break;
    default: return -1;
    }
    switch (kind) {
#define VALUES(Type, T)                                                              \
    case ID_fmi2Get##Type: {                                                         \
        size_t size = (size_t)get_u64(in);                                           \
        T *value = size == nvr * sizeof(T) ? worker_room(0, size) : NULL;            \
        if (!value) return in->bad = 1, HSI_ERROR;                                   \
        int status = fmi2Get##Type(c, vr, nvr, value);                               \
        put_array(out, value, size);                                                 \
        return status;                                                               \
    }                                                                                \
    case ID_fmi2Set##Type: {                                                         \
        const T *value = get_array(in, &n);                                          \
        return n == nvr * sizeof(T) && !in->bad ? fmi2Set##Type(c, vr, nvr, value) : (in->bad = 1, HSI_ERROR); \
    }
        VALUES(Real, fmi2Real)
        VALUES(Integer, fmi2Integer)
        VALUES(Boolean, fmi2Boolean)
#undef VALUES
    case ID_fmi2GetString: {
        n = (size_t)get_u64(in);
        fmi2String *value = n == nvr ? worker_room(0, n * sizeof *value) : NULL;
        if (!value) return in->bad = 1, HSI_ERROR;
        int status = fmi2GetString(c, vr, nvr, value);
        for (size_t i = 0; status < HSI_ERROR && i < n; i++) put_string(out, value[i]);
        return status;
    }
    case ID_fmi2SetString: {
        n = (size_t)get_u64(in);
        const char **value = n == nvr ? worker_strings(in, n) : NULL;
        return value && !in->bad ? fmi2SetString(c, vr, nvr, value) : (in->bad = 1, HSI_ERROR);
    }
    case ID_fmi2SetRealInputDerivatives: {
        const fmi2Integer *order = get_array(in, &n);
        const fmi2Real *value = get_array(in, &nk);
        if (n != nvr * sizeof *order || nk != nvr * sizeof *value) return in->bad = 1, HSI_ERROR;
        return fmi2SetRealInputDerivatives(c, vr, nvr, order, value);
    }
    case ID_fmi2GetRealOutputDerivatives: {
        const fmi2Integer *order = get_array(in, &n);
        size_t size = (size_t)get_u64(in);
        fmi2Real *value = n == nvr * sizeof *order && size == nvr * sizeof *value ? worker_room(0, size) : NULL;
        if (!value) return in->bad = 1, HSI_ERROR;
        int status = fmi2GetRealOutputDerivatives(c, vr, nvr, order, value);
        put_array(out, value, size);
        return status;
    }
    case ID_fmi2GetDirectionalDerivative: { /* vr: the unknowns */
        const unsigned *knowns = worker_vrs(in, &nk);
        const fmi2Real *seed = get_array(in, &n);
        fmi2Real *sensitivity = n == nk * sizeof *seed ? worker_room(0, nvr * sizeof *sensitivity) : NULL;
        if (!sensitivity) return in->bad = 1, HSI_ERROR;
        int status = fmi2GetDirectionalDerivative(c, vr, nvr, knowns, nk, seed, sensitivity);
        put_array(out, sensitivity, nvr * sizeof *sensitivity);
        return status;
    }
    }
    return -1;
}

/* The FMU states (the worker's pointers, as words) and the status queries; -1 for another call. */
static int serve_states(uint32_t kind, Wire *in, Wire *out)
{
    fmi2Component c = worker_instance;
    switch (kind) {
        WORKER_FMU_STATES(fmi2FMUstate, fmi2Byte, fmi2GetFMUstate, fmi2SetFMUstate, fmi2FreeFMUstate,
                          fmi2SerializedFMUstateSize, fmi2SerializeFMUstate, fmi2DeSerializeFMUstate)
        /* the status queries: the kind asked, one word answered */
#define QUERY(Name, T, put)                                                   \
    case ID_fmi2Get##Name: {                                                  \
        T value = 0;                                                          \
        int status = fmi2Get##Name(c, (fmi2StatusKind)get_u64(in), &value);   \
        put(out, value);                                                      \
        return status;                                                        \
    }
        QUERY(Status, fmi2Status, put_u64)
        QUERY(RealStatus, fmi2Real, put_f64)
        QUERY(IntegerStatus, fmi2Integer, put_u64)
        QUERY(BooleanStatus, fmi2Boolean, put_u64)
#undef QUERY
    case ID_fmi2GetStringStatus: {
        fmi2String value = NULL;
        int status = fmi2GetStringStatus(c, (fmi2StatusKind)get_u64(in), &value);
        put_string(out, status < HSI_ERROR ? value : NULL);
        return status;
    }
    }
    return -1;
}

int worker_serve(uint32_t kind, Wire *in, Wire *out)
{
    fmi2Component c = worker_instance;
    int status = serve_values(kind, in, out);
    if (status < 0) status = serve_states(kind, in, out);
    if (status >= 0) return status;
    size_t n;
    switch (kind) {
    case ID_fmi2EnterInitializationMode: return fmi2EnterInitializationMode(c);
    case ID_fmi2ExitInitializationMode: return fmi2ExitInitializationMode(c);
    case ID_fmi2Terminate: return fmi2Terminate(c);
    case ID_fmi2Reset: return fmi2Reset(c);
    case ID_fmi2CancelStep: return fmi2CancelStep(c);
    case ID_fmi2FreeInstance: worker_free(); return HSI_OK;
    case ID_fmi2SetDebugLogging: {
        fmi2Boolean on = (fmi2Boolean)get_u64(in);
        n = (size_t)get_u64(in);
        const char **categories = worker_strings(in, n);
        return categories && !in->bad ? fmi2SetDebugLogging(c, on, n, categories) : HSI_ERROR;
    }
    case ID_fmi2SetupExperiment: {
        fmi2Boolean tolerance_defined = (fmi2Boolean)get_u64(in);
        double tolerance = get_f64(in), start = get_f64(in);
        fmi2Boolean stop_defined = (fmi2Boolean)get_u64(in);
        double stop = get_f64(in);
        return in->bad ? HSI_ERROR : fmi2SetupExperiment(c, tolerance_defined, tolerance, start, stop_defined, stop);
    }
    case ID_fmi2DoStep: {
        double t = get_f64(in), h = get_f64(in);
        fmi2Boolean no_set_state = (fmi2Boolean)get_u64(in);
        return in->bad ? HSI_ERROR : fmi2DoStep(c, t, h, no_set_state);
    }
    }
    in->bad = 1; /* no such function */
    return HSI_ERROR;
}
#endif
