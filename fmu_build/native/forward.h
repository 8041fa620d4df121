/* What loader.c and wrapped.c share: the lists of FMI functions the loader forwards to pythonfmu's library
 * (assembly trampolines in loader.c) and of those it wraps (written out in wrapped.c), the pointers to
 * pythonfmu's functions (set by loader.c once its library is loaded), and the log flush that wrapped.c gives
 * every instance record (direct.c calls it through the record, so it depends on neither file). */
#ifndef HSI_FORWARD_H
#define HSI_FORWARD_H

#include "direct.h"

/* The FMI functions forwarded unchanged (the component the host passes is our record: the trampolines load
 * pythonfmu's from it); WRAPPED are written out in wrapped.c, the instantiate and version functions in loader.c. */
#if HSI_FMI_VERSION == 2
#define FORWARDED(X) \
    X(fmi2SetDebugLogging) X(fmi2EnterInitializationMode) \
    X(fmi2ExitInitializationMode) X(fmi2Terminate) X(fmi2GetInteger) \
    X(fmi2GetBoolean) X(fmi2GetString) X(fmi2SetInteger) X(fmi2SetBoolean) X(fmi2SetString) \
    X(fmi2GetFMUstate) X(fmi2SetFMUstate) X(fmi2FreeFMUstate) X(fmi2SerializedFMUstateSize) \
    X(fmi2SerializeFMUstate) X(fmi2DeSerializeFMUstate) X(fmi2GetDirectionalDerivative) \
    X(fmi2CancelStep) \
    X(fmi2GetStatus) X(fmi2GetIntegerStatus) X(fmi2GetStringStatus)
#define SERVED_OUT_OF_PROCESS(X) FORWARDED(X)
#define NOT_OUT_OF_PROCESS(X)
#define WRAPPED(X) \
    X(fmi2FreeInstance) X(fmi2Reset) X(fmi2GetReal) X(fmi2SetReal) X(fmi2DoStep) X(fmi2GetRealStatus) \
    X(fmi2GetBooleanStatus) X(fmi2SetRealInputDerivatives) X(fmi2SetupExperiment) X(fmi2GetRealOutputDerivatives)
#elif HSI_FMI_VERSION == 3
/* Served out of process (remote_fmi3.c), and not: Model Exchange and clocks, which our co-simulation models do
 * not have (out of process they answer Error with one line). */
#define SERVED_OUT_OF_PROCESS(X) \
    X(fmi3DeserializeFMUState) X(fmi3EnterConfigurationMode) X(fmi3EnterEventMode) \
    X(fmi3EnterInitializationMode) X(fmi3EnterStepMode) X(fmi3ExitConfigurationMode) \
    X(fmi3ExitInitializationMode) X(fmi3FreeFMUState) X(fmi3GetAdjointDerivative) X(fmi3GetBinary) \
    X(fmi3GetBoolean) X(fmi3GetDirectionalDerivative) X(fmi3GetFMUState) X(fmi3GetFloat32) X(fmi3GetInt16) \
    X(fmi3GetInt32) X(fmi3GetInt64) X(fmi3GetInt8) X(fmi3GetNumberOfVariableDependencies) \
    X(fmi3GetOutputDerivatives) X(fmi3GetString) X(fmi3GetUInt16) X(fmi3GetUInt32) X(fmi3GetUInt64) \
    X(fmi3GetUInt8) X(fmi3GetVariableDependencies) X(fmi3SerializeFMUState) X(fmi3SerializedFMUStateSize) \
    X(fmi3SetBinary) X(fmi3SetBoolean) X(fmi3SetDebugLogging) X(fmi3SetFMUState) X(fmi3SetFloat32) \
    X(fmi3SetInt16) X(fmi3SetInt32) X(fmi3SetInt64) X(fmi3SetInt8) X(fmi3SetString) X(fmi3SetUInt16) \
    X(fmi3SetUInt32) X(fmi3SetUInt64) X(fmi3SetUInt8) X(fmi3Terminate) X(fmi3UpdateDiscreteStates)
#define NOT_OUT_OF_PROCESS(X) \
    X(fmi3ActivateModelPartition) X(fmi3CompletedIntegratorStep) X(fmi3EnterContinuousTimeMode) \
    X(fmi3EvaluateDiscreteStates) X(fmi3GetClock) X(fmi3GetContinuousStateDerivatives) \
    X(fmi3GetContinuousStates) X(fmi3GetEventIndicators) X(fmi3GetIntervalDecimal) X(fmi3GetIntervalFraction) \
    X(fmi3GetNominalsOfContinuousStates) X(fmi3GetNumberOfContinuousStates) X(fmi3GetNumberOfEventIndicators) \
    X(fmi3GetShiftDecimal) X(fmi3GetShiftFraction) X(fmi3SetClock) X(fmi3SetContinuousStates) \
    X(fmi3SetIntervalDecimal) X(fmi3SetIntervalFraction) X(fmi3SetShiftDecimal) X(fmi3SetShiftFraction) \
    X(fmi3SetTime)
#define FORWARDED(X) SERVED_OUT_OF_PROCESS(X) NOT_OUT_OF_PROCESS(X)
#define WRAPPED(X) X(fmi3FreeInstance) X(fmi3Reset) X(fmi3GetFloat64) X(fmi3SetFloat64) X(fmi3DoStep)
#else
#error HSI_FMI_VERSION must be 2 or 3
#endif

/* pythonfmu's function of each name (hsi_refused until its library is loaded; out of process, remote_fmi<2|3>.c's). */
#define HSI_DECLARE_POINTER(name) extern void *hsi_fwd_##name;
FORWARDED(HSI_DECLARE_POINTER)
WRAPPED(HSI_DECLARE_POINTER)
#undef HSI_DECLARE_POINTER

/* What the slave logged during a direct call, passed to the host: an empty pythonfmu setReal (setFloat64), which
 * flushes pythonfmu's log queue (wrapped.c; the record's flush_log). */
void hsi_flush_log(HsiInstance *record);

#endif
