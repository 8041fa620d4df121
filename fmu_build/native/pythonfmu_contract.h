/* The C side of what the FMUs assume of pythonfmu's and pythonfmu3's internals (every assumption, where it is
 * relied on and the test that proves it: components/fmus/pythonfmu_contract.py).
 *
 * HSI_LIBRARY and HSI_LIBRARY_RELEASE, given by fmu_build/native.py from that module, name the library whose
 * export binary sits beside this loader and its release: at the first instantiation the loader refuses, in one
 * line, a Python environment whose package of that library is another release (its Python half would not
 * be what the binary and the workarounds expect). The record's layout the trampolines rely on is checked where
 * the record is defined (direct.h). */
#ifndef HSI_PYTHONFMU_CONTRACT_H
#define HSI_PYTHONFMU_CONTRACT_H

#if !defined(HSI_LIBRARY) || !defined(HSI_LIBRARY_RELEASE)
#error "HSI_LIBRARY and HSI_LIBRARY_RELEASE must be defined (fmu_build/native.py)"
#endif

#endif
