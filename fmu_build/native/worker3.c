/* The worker's FMI 3.0 calls (worker.h): each request unpacked in the words remote_fmi3.c packs, the call made
 * on the instance in process, its answer packed. */
#if HSI_FMI_VERSION == 3
#include <stdint.h>

#include "fmi.h"
#include "worker.h"

static void logger(fmi3InstanceEnvironment environment, fmi3Status status, fmi3String category, fmi3String message)
{
    (void)environment;
    worker_log((int)status, category, message);
}

int worker_instantiate(Wire *in)
{
    const char *name = get_string(in), *token = get_string(in), *resources = get_string(in);
    fmi3Boolean visible = get_u64(in), logging = get_u64(in), event_mode = get_u64(in), early = get_u64(in);
    size_t n = 0;
    const unsigned *required = worker_vrs(in, &n);
    if (in->bad) return HSI_ERROR;
    worker_instance = fmi3InstantiateCoSimulation(name, token, resources, visible, logging, event_mode, early,
                                                  required, n, NULL, logger, NULL);
    return worker_instance ? HSI_OK : HSI_ERROR;
}

void worker_free(void)
{
    fmi3FreeInstance(worker_instance);
    worker_instance = NULL;
}

/* The calls on a valueReference list (first in their request); -1 for another call. */
static int serve_values(uint32_t kind, Wire *in, Wire *out)
{
    fmi3Instance c = worker_instance;
    size_t nvr = 0, size = 0, n = 0;
    const unsigned *vr;
    switch (kind) {
#define VALUES(Type, T)                                                                              \
    case ID_fmi3Get##Type: {                                                                         \
        vr = worker_vrs(in, &nvr);                                                                   \
        size = (size_t)get_u64(in);                                                                  \
        T *value = size % sizeof(T) == 0 ? worker_room(0, size) : NULL;                              \
        if (!value || in->bad) return in->bad = 1, HSI_ERROR;                                        \
        int status = fmi3Get##Type(c, vr, nvr, value, size / sizeof(T));                            \
        put_array(out, value, size);                                                                 \
        return status;                                                                               \
    }                                                                                                \
    case ID_fmi3Set##Type: {                                                                         \
        vr = worker_vrs(in, &nvr);                                                                   \
        const T *value = get_array(in, &size);                                                       \
        if (size % sizeof(T) || in->bad) return in->bad = 1, HSI_ERROR;                              \
        return fmi3Set##Type(c, vr, nvr, value, size / sizeof(T));                                   \
    }
        FMI3_VALUE_TYPES(VALUES)
#undef VALUES
    case ID_fmi3GetString: {
        vr = worker_vrs(in, &nvr);
        n = (size_t)get_u64(in);
        fmi3String *value = n < WIRE_MAX / 8 ? worker_room(0, n * sizeof *value) : NULL;
        if (!value || in->bad) return in->bad = 1, HSI_ERROR;
        int status = fmi3GetString(c, vr, nvr, value, n);
        for (size_t i = 0; status < HSI_ERROR && i < n; i++) put_string(out, value[i]);
        return status;
    }
    case ID_fmi3SetString: {
        vr = worker_vrs(in, &nvr);
        n = (size_t)get_u64(in);
        const char **value = worker_strings(in, n);
        return value && !in->bad ? fmi3SetString(c, vr, nvr, value, n) : (in->bad = 1, HSI_ERROR);
    }
    case ID_fmi3GetBinary: {
        vr = worker_vrs(in, &nvr);
        n = (size_t)get_u64(in);
        size_t *sizes = n < WIRE_MAX / 8 ? worker_room(1, n * sizeof *sizes) : NULL;
        fmi3Binary *value = sizes ? worker_room(0, n * sizeof *value) : NULL;
        if (!value || in->bad) return in->bad = 1, HSI_ERROR;
        int status = fmi3GetBinary(c, vr, nvr, sizes, value, n);
        for (size_t i = 0; status < HSI_ERROR && i < n; i++) put_array(out, value[i], sizes[i]);
        return status;
    }
    case ID_fmi3SetBinary: {
        vr = worker_vrs(in, &nvr);
        n = (size_t)get_u64(in);
        size_t *sizes = n < WIRE_MAX / 8 ? worker_room(1, n * sizeof *sizes) : NULL;
        fmi3Binary *value = sizes ? worker_room(0, n * sizeof *value) : NULL;
        for (size_t i = 0; value && i < n; i++) value[i] = get_array(in, &sizes[i]);
        return value && !in->bad ? fmi3SetBinary(c, vr, nvr, sizes, value, n) : (in->bad = 1, HSI_ERROR);
    }
    case ID_fmi3GetOutputDerivatives: {
        vr = worker_vrs(in, &nvr);
        const fmi3Int32 *orders = get_array(in, &n);
        size = (size_t)get_u64(in) * sizeof(fmi3Float64);
        fmi3Float64 *value = n == nvr * sizeof *orders ? worker_room(0, size) : NULL;
        if (!value || in->bad) return in->bad = 1, HSI_ERROR;
        int status = fmi3GetOutputDerivatives(c, vr, nvr, orders, value, size / sizeof *value);
        put_array(out, value, size);
        return status;
    }
    }
    return -1;
}

/* The FMU states (the worker's pointers, as words) and the derivatives and dependencies; -1 for another call. */
static int serve_states(uint32_t kind, Wire *in, Wire *out)
{
    fmi3Instance c = worker_instance;
    switch (kind) {
        WORKER_FMU_STATES(fmi3FMUState, fmi3Byte, fmi3GetFMUState, fmi3SetFMUState, fmi3FreeFMUState,
                          fmi3SerializedFMUStateSize, fmi3SerializeFMUState, fmi3DeserializeFMUState)
    case ID_fmi3GetDirectionalDerivative:
    case ID_fmi3GetAdjointDerivative: {
        size_t nu, nk, nseed;
        const unsigned *unknowns = worker_vrs(in, &nu), *knowns = worker_vrs(in, &nk);
        const fmi3Float64 *seed = get_array(in, &nseed);
        size_t nsensitivity = (size_t)get_u64(in);
        fmi3Float64 *sensitivity = nsensitivity < WIRE_MAX / 8 ? worker_room(0, nsensitivity * 8) : NULL;
        if (!sensitivity || in->bad) return in->bad = 1, HSI_ERROR;
        int status = (kind == ID_fmi3GetAdjointDerivative ? fmi3GetAdjointDerivative : fmi3GetDirectionalDerivative)(
            c, unknowns, nu, knowns, nk, seed, nseed / sizeof *seed, sensitivity, nsensitivity);
        put_array(out, sensitivity, nsensitivity * sizeof *sensitivity);
        return status;
    }
    case ID_fmi3GetNumberOfVariableDependencies: {
        size_t n = 0;
        int status = fmi3GetNumberOfVariableDependencies(c, (fmi3ValueReference)get_u64(in), &n);
        put_u64(out, n);
        return status;
    }
    case ID_fmi3GetVariableDependencies: {
        fmi3ValueReference dependent = (fmi3ValueReference)get_u64(in);
        size_t n = (size_t)get_u64(in);
        size_t *elements = n < WIRE_MAX / 8 ? worker_room(0, n * sizeof *elements) : NULL;
        size_t *independent_elements = elements ? worker_room(1, n * sizeof *independent_elements) : NULL;
        fmi3ValueReference *independents = independent_elements ? worker_room(2, n * sizeof *independents) : NULL;
        fmi3DependencyKind *kinds = independents ? worker_room(3, n * sizeof *kinds) : NULL;
        if (!kinds) return in->bad = 1, HSI_ERROR;
        int status = fmi3GetVariableDependencies(c, dependent, elements, independents, independent_elements, kinds, n);
        put_array(out, elements, n * sizeof *elements);
        put_array(out, independents, n * sizeof *independents);
        put_array(out, independent_elements, n * sizeof *independent_elements);
        put_array(out, kinds, n * sizeof *kinds);
        return status;
    }
    }
    return -1;
}

int worker_serve(uint32_t kind, Wire *in, Wire *out)
{
    fmi3Instance c = worker_instance;
    int status = serve_values(kind, in, out);
    if (status < 0) status = serve_states(kind, in, out);
    if (status >= 0) return status;
    switch (kind) {
    case ID_fmi3EnterConfigurationMode: return fmi3EnterConfigurationMode(c);
    case ID_fmi3ExitConfigurationMode: return fmi3ExitConfigurationMode(c);
    case ID_fmi3ExitInitializationMode: return fmi3ExitInitializationMode(c);
    case ID_fmi3EnterEventMode: return fmi3EnterEventMode(c);
    case ID_fmi3EnterStepMode: return fmi3EnterStepMode(c);
    case ID_fmi3Terminate: return fmi3Terminate(c);
    case ID_fmi3Reset: return fmi3Reset(c);
    case ID_fmi3FreeInstance: worker_free(); return HSI_OK;
    case ID_fmi3SetDebugLogging: {
        fmi3Boolean on = get_u64(in);
        size_t n = (size_t)get_u64(in);
        const char **categories = worker_strings(in, n);
        return categories && !in->bad ? fmi3SetDebugLogging(c, on, n, categories) : HSI_ERROR;
    }
    case ID_fmi3EnterInitializationMode: {
        fmi3Boolean tolerance_defined = get_u64(in);
        double tolerance = get_f64(in), start = get_f64(in);
        fmi3Boolean stop_defined = get_u64(in);
        double stop = get_f64(in);
        return in->bad ? HSI_ERROR
                       : fmi3EnterInitializationMode(c, tolerance_defined, tolerance, start, stop_defined, stop);
    }
    case ID_fmi3DoStep: {
        double t = get_f64(in), h = get_f64(in), last = t;
        fmi3Boolean no_set_state = get_u64(in), event = false, stop = false, early = false;
        if (in->bad) return HSI_ERROR;
        status = fmi3DoStep(c, t, h, no_set_state, &event, &stop, &early, &last);
        put_u64(out, event);
        put_u64(out, stop);
        put_u64(out, early);
        put_f64(out, last);
        return status;
    }
    case ID_fmi3UpdateDiscreteStates: {
        fmi3Boolean flags[5] = {false, false, false, false, false};
        double next = 0;
        status = fmi3UpdateDiscreteStates(c, &flags[0], &flags[1], &flags[2], &flags[3], &flags[4], &next);
        for (int i = 0; i < 5; i++) put_u64(out, flags[i]);
        put_f64(out, next);
        return status;
    }
    }
    in->bad = 1; /* no such function */
    return HSI_ERROR;
}
#endif
