/* hsi-cosim's direct access: getReal/setReal (getFloat64/setFloat64) of vector elements and doStep served by
 * the FMU's binary itself, without pythonfmu's per-call conversions (lists of Python ints and floats, method
 * lookup by name, a log flush that builds strings: 1-2 us a call, and 30 ns a value).
 *
 * Every Real vector of an hsi-cosim FMU lives in one contiguous float64 store (components/fmus/model_base.py).
 * While pythonfmu instantiates the slave, the slave hands over (components/fmus/access.py, protocol 6, its
 * DirectAccess):
 * the store, its flags [stale, initializing, interpolating, rates fresh] (a bytearray), the callables that
 * recompute stale outputs, step, and plan a valueReference list, the rates (2 x the store's size, float64) that
 * input derivatives are written into, and the callable and buffer of the output derivatives. Then
 * - setReal copies the host's values into the store at the list's positions and marks the outputs stale
 *   where the list's plan says so (its stale_if, which the slave's own _touch reads too): no Python at all;
 * - getReal recomputes stale outputs (one Python call) and copies them out;
 * - doStep calls the slave's do_step directly;
 * - fmi2SetRealInputDerivatives writes the derivatives into the rates at the list's positions (zeroed first
 *   where the step to come is not yet marked) and marks the step to come as interpolating (the slave clears
 *   the mark after it, and reads the rates only while it is set): no Python at all; a list with an element
 *   that is not an input is refused (fmi2Error), as FMI defines derivatives of inputs only;
 * - fmi2GetRealOutputDerivatives has the slave compute its output derivatives into the output rates (one
 *   Python call, which refuses an order above the model's maxOutputDerivativeOrder) and copies them out; no
 *   Python where they are fresh (the flag rates fresh: the slave computed them with its outputs, for input
 *   derivatives given, and neither a set, new derivatives nor a stale output came since);
 * - a list seen for the first time is planned once by the slave and kept in a hash table per direction, so any
 *   number of lists is served at the same cost (up to LISTS_MAX per direction; past it the table starts again).
 * Whatever it cannot serve -- a scalar variable, a parameter, another type, a slave of another protocol --
 * goes through pythonfmu as before, and so do all other functions. Messages the slave logs during a direct
 * call are passed to the host by an empty pythonfmu setReal, which flushes pythonfmu's log queue.
 * HSI_COSIM_DIRECT=0 in the environment turns direct access off (docs/fmus.md, "Direct access").
 *
 * The exported FMI functions that use it are in wrapped.c. Compiled into the loader (fmu_build/native.py);
 * every Python function is looked up with dlsym.
 */
#include "direct.h"

#include <dlfcn.h>
#include <pthread.h>
#include <stdlib.h>
#include <string.h>

#define PROTOCOL 6
#define TEXT_OF_(x) #x
#define TEXT_OF(x) TEXT_OF_(x) /* a macro's value as a string literal */
enum { STALE = 0, INITIALIZING = 1, INTERPOLATING = 2, RATES_FRESH = 3 };

/* ---- the Python functions ------------------------------------------------------------------------ */

static struct {
    int bound;
    __typeof__(PyGILState_Ensure) *Ensure;
    __typeof__(PyGILState_Release) *Release;
    __typeof__(PySys_GetObject) *SysGet;
    __typeof__(PySys_SetObject) *SysSet;
    __typeof__(PyDict_New) *DictNew;
    __typeof__(PyDict_SetItem) *DictSet;
    __typeof__(PyDict_DelItem) *DictDel;
    __typeof__(PyLong_FromUnsignedLong) *FromUnsigned;
    __typeof__(PyLong_AsLong) *AsLong;
    __typeof__(PyThread_get_thread_ident) *ThreadIdent;
    __typeof__(PyList_New) *ListNew;
    __typeof__(PyList_Size) *ListSize;
    __typeof__(PyList_GetItem) *ListGet;
    __typeof__(PyList_SetItem) *ListSet;
    __typeof__(PyTuple_Size) *TupleSize;
    __typeof__(PyTuple_GetItem) *TupleGet;
    __typeof__(PyObject_GetBuffer) *GetBuffer;
    __typeof__(PyBuffer_Release) *BufferRelease;
    __typeof__(PyBytes_AsStringAndSize) *BytesData;
    __typeof__(PyFloat_FromDouble) *FromDouble;
    __typeof__(PyBool_FromLong) *FromBool;
    __typeof__(PyObject_Vectorcall) *Vectorcall;
    __typeof__(PyObject_CallNoArgs) *CallNoArgs;
    __typeof__(PyObject_IsTrue) *IsTrue;
    __typeof__(PyErr_Clear) *ErrClear;
    __typeof__(Py_DecRef) *DecRef;
} py;

static pthread_once_t bound_once = PTHREAD_ONCE_INIT;

/* Python is running when this is called (loader.c has started it or found the host's). */
static void bind_python(void)
{
#define BIND(field, name) if (!(py.field = (__typeof__(py.field))dlsym(RTLD_DEFAULT, #name))) return;
    BIND(Ensure, PyGILState_Ensure) BIND(Release, PyGILState_Release) BIND(SysGet, PySys_GetObject)
    BIND(SysSet, PySys_SetObject) BIND(DictNew, PyDict_New) BIND(DictSet, PyDict_SetItem)
    BIND(DictDel, PyDict_DelItem) BIND(FromUnsigned, PyLong_FromUnsignedLong) BIND(AsLong, PyLong_AsLong)
    BIND(ThreadIdent, PyThread_get_thread_ident) BIND(ListNew, PyList_New) BIND(ListSize, PyList_Size)
    BIND(ListGet, PyList_GetItem) BIND(ListSet, PyList_SetItem) BIND(TupleSize, PyTuple_Size)
    BIND(TupleGet, PyTuple_GetItem) BIND(GetBuffer, PyObject_GetBuffer) BIND(BufferRelease, PyBuffer_Release)
    BIND(BytesData, PyBytes_AsStringAndSize) BIND(FromDouble, PyFloat_FromDouble) BIND(FromBool, PyBool_FromLong)
    BIND(Vectorcall, PyObject_Vectorcall) BIND(CallNoArgs, PyObject_CallNoArgs) BIND(IsTrue, PyObject_IsTrue)
    BIND(ErrClear, PyErr_Clear) BIND(DecRef, Py_DecRef)
#undef BIND
    py.bound = 1;
}

/* ---- the record and the slave's offer -------------------------------------------------------------- */

static void forget_lists(VrListCache *cache)
{
    for (size_t i = 0; i < cache->capacity; i++) {
        free(cache->slots[i].vrs);
        free(cache->slots[i].positions);
    }
    free(cache->slots);
    memset(cache, 0, sizeof *cache);
}

/* FNV-1a over the references and their count. */
static uint64_t hash_of(const unsigned *vr, size_t nvr)
{
    uint64_t h = 14695981039346656037ULL ^ (uint64_t)nvr;
    for (size_t i = 0; i < nvr; i++) h = (h ^ vr[i]) * 1099511628211ULL;
    return h;
}

/* The list's slot in the table: its own, or the empty one where it belongs (there always is one). */
static VrList *slot_of(const VrListCache *cache, uint64_t hash, const unsigned *vr, size_t nvr)
{
    const size_t mask = cache->capacity - 1;
    for (size_t i = (size_t)hash & mask;; i = (i + 1) & mask) {
        VrList *list = &cache->slots[i];
        if (!list->used
            || (list->hash == hash && list->nvr == nvr && (!nvr || !memcmp(list->vrs, vr, nvr * sizeof *vr))))
            return list;
    }
}

/* Room for one list more: the table doubled (its lists moved) when it would be more than 3/4 used. */
static int make_room(VrListCache *cache)
{
    if (cache->used >= LISTS_MAX) forget_lists(cache); /* a host making lists without end: start again */
    if (4 * (cache->used + 1) <= 3 * cache->capacity) return 1;
    const size_t capacity = cache->capacity ? 2 * cache->capacity : 16;
    VrList *slots = calloc(capacity, sizeof *slots);
    if (!slots) return 0;
    for (size_t i = 0; i < cache->capacity; i++) {
        const VrList *list = &cache->slots[i];
        if (!list->used) continue;
        size_t k = (size_t)list->hash & (capacity - 1);
        while (slots[k].used) k = (k + 1) & (capacity - 1);
        slots[k] = *list;
    }
    free(cache->slots);
    cache->slots = slots;
    cache->capacity = capacity;
    return 1;
}

/* With the GIL: sys._hsi_cosim_direct[this thread] = a new list, kept in record->slot. */
static void open_slot(HsiInstance *record)
{
    PyObject *waiting = py.SysGet("_hsi_cosim_direct"); /* borrowed */
    if (!waiting) {
        PyObject *made = py.DictNew();
        if (!made || py.SysSet("_hsi_cosim_direct", made) < 0) {
            if (made) py.DecRef(made);
            py.ErrClear();
            return;
        }
        py.DecRef(made);
        waiting = py.SysGet("_hsi_cosim_direct");
    }
    PyObject *key = py.FromUnsigned(py.ThreadIdent());
    record->slot = py.ListNew(0);
    if (!key || !record->slot || !waiting || py.DictSet(waiting, key, record->slot) < 0) {
        py.ErrClear();
        if (record->slot) py.DecRef(record->slot);
        record->slot = NULL;
    }
    if (key) py.DecRef(key);
}

/* With the GIL: the offered access taken from the slot (if it is one of this protocol), the slot closed. */
static void take_offer(HsiInstance *record)
{
    if (!record->slot) return;
    PyObject *waiting = py.SysGet("_hsi_cosim_direct");
    PyObject *key = py.FromUnsigned(py.ThreadIdent());
    if (waiting && key && py.DictDel(waiting, key) < 0) py.ErrClear();
    if (key) py.DecRef(key);
    /* the slave's offer, called now that pythonfmu has built it: a DirectAccess (a new reference) */
    PyObject *offer = py.ListSize(record->slot) == 1 ? py.ListGet(record->slot, 0) : NULL;
    PyObject *access = offer ? py.CallNoArgs(offer) : NULL;
    record->path = "pythonfmu's path: the slave offered no direct access (not an hsi-cosim model)";
    if (access && !(py.TupleSize(access) == 10 && py.AsLong(py.TupleGet(access, 0)) == PROTOCOL))
        record->path = "pythonfmu's path: the slave offered direct access of another protocol "
                       "(this loader's: " TEXT_OF(PROTOCOL) ")";
    else if (access) {
        record->path = "pythonfmu's path: the slave's buffers are not laid out as this loader reads them";
        Py_buffer *store = &record->store, *flags = &record->flags, *rates = &record->rates, *out = &record->out_rates;
        int taken = 0; /* buffers taken: store, flags, rates, output rates */
        const int writable = PyBUF_WRITABLE | PyBUF_FORMAT | PyBUF_C_CONTIGUOUS;
        if (py.GetBuffer(py.TupleGet(access, 1), store, writable) == 0) {
            taken = 1;
            if (store->itemsize == 8 && store->format && strchr(store->format, 'd')
                && py.GetBuffer(py.TupleGet(access, 2), flags, PyBUF_WRITABLE) == 0) {
                taken = 2;
                if (flags->len >= 4 && py.GetBuffer(py.TupleGet(access, 7), rates, writable) == 0) {
                    taken = 3;
                    if (rates->len == 2 * store->len && rates->itemsize == 8
                        && py.GetBuffer(py.TupleGet(access, 9), out, writable) == 0) {
                        taken = 4;
                        if (out->itemsize == 8 && (!store->len || out->len % store->len == 0)) {
                            record->access = access; /* kept: the reference the offer gave */
                            record->values = store->buf;
                            record->rates_of = rates->buf;
                            record->out_rates_of = out->buf;
                            record->out_orders = store->len ? (size_t)(out->len / store->len) : 0;
                            record->flag = flags->buf;
                            record->refresh = py.TupleGet(access, 3);
                            record->do_step = py.TupleGet(access, 4);
                            record->plan = py.TupleGet(access, 5);
                            record->log_queue = py.TupleGet(access, 6);
                            record->output_rates = py.TupleGet(access, 8);
                            record->path = "direct access: getReal/setReal of vector elements, doStep and the "
                                           "input and output derivatives served by the FMU's binary (protocol "
                                           TEXT_OF(PROTOCOL) ")";
                        }
                    }
                }
            }
        }
        if (!record->access) { /* an offer this loader cannot use: every buffer it took given back */
            if (taken >= 4) py.BufferRelease(out);
            if (taken >= 3) py.BufferRelease(rates);
            if (taken >= 2) py.BufferRelease(flags);
            if (taken >= 1) py.BufferRelease(store);
        }
    }
    if (access && !record->access) py.DecRef(access);
    py.ErrClear();
    py.DecRef(record->slot);
    record->slot = NULL;
}

/* With the GIL: direct access given up (before a reset or at free). */
static void drop_access(HsiInstance *record)
{
    if (record->access) {
        py.BufferRelease(&record->store);
        py.BufferRelease(&record->flags);
        py.BufferRelease(&record->rates);
        py.BufferRelease(&record->out_rates);
        py.DecRef(record->access);
        record->access = record->refresh = record->do_step = record->plan = NULL;
        record->log_queue = record->output_rates = NULL;
    }
    forget_lists(&record->gets);
    forget_lists(&record->sets);
}

static int wanted(void)
{
    const char *setting = getenv("HSI_COSIM_DIRECT");
    return !(setting && !strcmp(setting, "0"));
}

/* The slot opened before pythonfmu makes a slave (at instantiation or reset), where direct access is wanted. */
static void open_offer(HsiInstance *record)
{
    if (record->remote) return;
    record->path = !py.bound ? "pythonfmu's path: the loader found no Python functions to bind"
               : !wanted() ? "pythonfmu's path: HSI_COSIM_DIRECT=0" : "pythonfmu's path: no slot for the offer";
    if (py.bound && wanted()) {
        PyGILState_STATE gil = py.Ensure();
        open_slot(record);
        py.Release(gil);
    }
}

/* After: the offer taken (and given up again when pythonfmu made no slave). */
static void close_offer(HsiInstance *record, int made)
{
    if (record->slot) {
        PyGILState_STATE gil = py.Ensure();
        take_offer(record);
        if (!made) drop_access(record);
        py.Release(gil);
    }
}

HsiInstance *hsi_begin(void (*flush_log)(HsiInstance *), int remote)
{
    HsiInstance *record = calloc(1, sizeof *record);
    if (record) {
        record->flush_log = flush_log;
        record->remote = remote;
    }
    if (!remote) pthread_once(&bound_once, bind_python);
    if (record) open_offer(record);
    return record;
}

void *hsi_end(HsiInstance *record, void *component)
{
    if (!record) return NULL;
    close_offer(record, component != NULL);
    if (!component) {
        free(record);
        return NULL;
    }
    record->component = component;
    return record;
}

void hsi_release(HsiInstance *record)
{
    if (record->access) {
        PyGILState_STATE gil = py.Ensure();
        drop_access(record);
        py.Release(gil);
    }
}

/* ---- the direct calls -------------------------------------------------------------------------- */

/* The plan of a list (made by the slave the first time it is seen). */
static const VrList *list_of(HsiInstance *record, int setting, const unsigned *vr, size_t nvr)
{
    VrListCache *cache = setting ? &record->sets : &record->gets;
    const uint64_t hash = hash_of(vr, nvr);
    if (cache->capacity) {
        VrList *known = slot_of(cache, hash, vr, nvr);
        if (known->used) return known;
    }
    if (!make_room(cache)) return NULL;
    VrList *list = slot_of(cache, hash, vr, nvr);
    memset(list, 0, sizeof *list);
    list->vrs = malloc(nvr ? nvr * sizeof *vr : 1);
    if (!list->vrs) return NULL;
    if (nvr) memcpy(list->vrs, vr, nvr * sizeof *vr);
    list->nvr = nvr;
    list->hash = hash;
    list->used = 1;
    cache->used++;
    PyGILState_STATE gil = py.Ensure();
    PyObject *vrs = py.ListNew((Py_ssize_t)nvr);
    for (size_t i = 0; vrs && i < nvr; i++) py.ListSet(vrs, (Py_ssize_t)i, py.FromUnsigned(vr[i]));
    PyObject *args[2] = {vrs, py.FromBool(setting)};
    PyObject *answer = vrs && args[1] ? py.Vectorcall(record->plan, args, 2, NULL) : NULL;
    char *data;
    Py_ssize_t size;
    if (answer && py.TupleSize(answer) == 2 && py.BytesData(py.TupleGet(answer, 0), &data, &size) == 0) {
        size_t count = (size_t)size / sizeof(int64_t);
        list->positions = malloc(size ? (size_t)size : 1);
        if (list->positions) {
            memcpy(list->positions, data, (size_t)size);
            list->count = count;
            char *flags;
            Py_ssize_t nflags;
            list->served = py.BytesData(py.TupleGet(answer, 1), &flags, &nflags) == 0 && nflags == 3;
            if (list->served) {
                memcpy(list->stale_if, flags, 2);
                list->inputs = flags[2] != 0;
            }
            for (size_t i = 0; i < count; i++) /* never outside the store, whatever the slave said */
                if (list->positions[i] < 0 || list->positions[i] >= record->store.len / 8) list->served = 0;
        }
    }
    py.ErrClear(); /* None, or anything unexpected: pythonfmu serves the list */
    if (answer) py.DecRef(answer);
    if (args[1]) py.DecRef(args[1]);
    if (vrs) py.DecRef(vrs);
    py.Release(gil);
    return list;
}

/* With the GIL: a Python call's result as a status (its exception cleared), the log flushed after. */
static int finish_call(HsiInstance *record, PyObject *result, PyGILState_STATE gil, int failed)
{
    int status = !result ? HSI_FATAL : py.IsTrue(result) == 1 ? HSI_OK : failed;
    if (result) py.DecRef(result);
    else py.ErrClear();
    int pending = py.ListSize(record->log_queue) > 0;
    py.ErrClear();
    py.Release(gil);
    if (pending) record->flush_log(record);
    return status;
}

int hsi_set(HsiInstance *record, const unsigned *vr, size_t nvr, const double *value, size_t nvalue)
{
    const VrList *list = record->access ? list_of(record, 1, vr, nvr) : NULL;
    if (!list || !list->served || list->count != nvalue) return 0;
    double *store = record->values;
    for (size_t i = 0; i < nvalue; i++) store[list->positions[i]] = value[i];
    if (list->stale_if[record->flag[INITIALIZING] != 0]) record->flag[STALE] = 1; /* the slave's rule (access.py) */
    record->flag[RATES_FRESH] = 0; /* an output's derivative may depend on any input */
    return 1;
}

int hsi_get(HsiInstance *record, const unsigned *vr, size_t nvr, double *value, size_t nvalue, int *status)
{
    const VrList *list = record->access ? list_of(record, 0, vr, nvr) : NULL;
    if (!list || !list->served || list->count != nvalue) return 0;
    if (record->flag[STALE]) {
        PyGILState_STATE gil = py.Ensure();
        /* the instance itself is sound: an error, not fatal */
        *status = finish_call(record, py.CallNoArgs(record->refresh), gil, HSI_ERROR);
        if (*status != HSI_OK) return 1;
    }
    const double *store = record->values;
    for (size_t i = 0; i < nvalue; i++) value[i] = store[list->positions[i]];
    *status = HSI_OK;
    return 1;
}

int hsi_rates(HsiInstance *record, const unsigned *vr, size_t nvr, const int *order, const double *value, int *status)
{
    /* the list of every element at its first occurrence: a host gives orders 1 and 2 of one element in one call */
    const VrList *list = record->access ? list_of(record, 1, vr, nvr) : NULL;
    if (!list || !list->served || list->count != nvr) return 0;
    size_t size = (size_t)record->store.len / sizeof(double);
    if (!list->inputs) {
        *status = HSI_ERROR; /* derivatives of inputs only */
        return 1;
    }
    for (size_t i = 0; i < nvr; i++) {
        if (order[i] != 1 && order[i] != 2) {
            *status = HSI_ERROR; /* derivatives of the first and second order only */
            return 1;
        }
    }
    if (!record->flag[INTERPOLATING]) /* the first derivatives given for this step: the last step's are gone */
        memset(record->rates_of, 0, 2 * size * sizeof(double));
    for (size_t i = 0; i < nvr; i++)
        record->rates_of[(size_t)(order[i] - 1) * size + (size_t)list->positions[i]] = value[i];
    record->flag[INTERPOLATING] = 1;
    record->flag[RATES_FRESH] = 0;
    *status = HSI_OK;
    return 1;
}

int hsi_output_rates(HsiInstance *record, const unsigned *vr, size_t nvr, const int *order, double *value, int *status)
{
    const VrList *list = record->access ? list_of(record, 0, vr, nvr) : NULL;
    if (!list || !list->served || list->count != nvr) return 0;
    int asked = 0, below = 0; /* the highest order asked; 0 where one is below 1 (the slave says why not) */
    for (size_t i = 0; i < nvr; i++) {
        below |= order[i] < 1;
        asked = order[i] > asked ? order[i] : asked;
    }
    const size_t size = (size_t)record->store.len / sizeof(double);
    int fresh = record->flag[RATES_FRESH] && !record->flag[STALE];
    if (fresh && !below && asked >= 1 && (size_t)asked <= record->out_orders) {
        /* computed with the outputs, for these inputs and their derivatives: no Python */
        for (size_t i = 0; i < nvr; i++)
            value[i] = record->out_rates_of[(size_t)(order[i] - 1) * size + (size_t)list->positions[i]];
        *status = HSI_OK;
        return 1;
    }
    PyGILState_STATE gil = py.Ensure();
    PyObject *arg = py.FromUnsigned((unsigned long)(below ? 0 : asked));
    PyObject *result = arg ? py.Vectorcall(record->output_rates, &arg, 1, NULL) : NULL;
    if (arg) py.DecRef(arg);
    *status = finish_call(record, result, gil, HSI_ERROR);
    if (*status == HSI_OK && (size_t)asked > record->out_orders) *status = HSI_ERROR; /* never past its buffer */
    if (*status != HSI_OK) return 1;
    for (size_t i = 0; i < nvr; i++)
        value[i] = record->out_rates_of[(size_t)(order[i] - 1) * size + (size_t)list->positions[i]];
    return 1;
}

int hsi_step(HsiInstance *record, double t, double h)
{
    PyGILState_STATE gil = py.Ensure();
    PyObject *args[2] = {py.FromDouble(t), py.FromDouble(h)};
    PyObject *result = args[0] && args[1] ? py.Vectorcall(record->do_step, args, 2, NULL) : NULL;
    for (int i = 0; i < 2; i++)
        if (args[i]) py.DecRef(args[i]);
    int status = finish_call(record, result, gil, HSI_DISCARD); /* do_step returns False after logging why */
    record->last_successful_time = status == HSI_OK ? t + h : t;
    record->terminated = status != HSI_OK;
    return status;
}

int hsi_reset(HsiInstance *record, int (*reset)(void *))
{
    hsi_release(record);
    open_offer(record);
    int status = reset(record->component);
    close_offer(record, 1);
    record->last_successful_time = record->start_time;
    record->terminated = 0;
    return status;
}

void hsi_free(HsiInstance *record, void (*free_instance)(void *))
{
    if (!record) return;
    free_instance(record->component);
    hsi_release(record);
    free(record);
}
