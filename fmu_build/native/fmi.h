/* The FMI standard's own headers for the version built (FMPy ships them, fmpy/c-code; fmu_build/native.py puts
 * that folder on the include path), so that the compiler checks every function the loader defines in C
 * (wrapped.c, loader.c) against the standard's prototype: a wrong type is a build error, not a host's crash.
 * The forwarded functions are assembly trampolines that touch no argument but the first (loader.c). */
#ifndef HSI_FMI_H
#define HSI_FMI_H

#if HSI_FMI_VERSION == 2
#include "fmi2Functions.h"
#elif HSI_FMI_VERSION == 3
#include "fmi3Functions.h"
#else
#error HSI_FMI_VERSION must be 2 or 3
#endif

#endif
