"""Turns the FMU sources in ``components/fmus`` into FMI 2.0 or FMI 3.0 co-simulation FMUs.

``build_fmu(type, out_dir, structure, fmi_version=2)`` builds one FMU type for one
structure (number of robots, coordinates, obstacles, channel width) and skips the
build when an FMU with the same sources and structure is already there;
``build_script`` builds an FMU of one's own. ``native`` compiles the loader that
each FMU carries as its binary, for hosts without Python.
"""
from fmu_build.build import (
    FMU_DIR_VARIABLE,
    FMU_TYPES,
    STRUCTURE_KEYS,
    UnsupportedLibrary,
    available_memory,
    build_all,
    build_fmu,
    build_script,
    default_fmu_dir,
    estimated_memory,
    fmu_filename,
    resolve_structure,
)

__all__ = ["FMU_DIR_VARIABLE", "FMU_TYPES", "STRUCTURE_KEYS", "UnsupportedLibrary", "available_memory", "build_all",
           "build_fmu", "build_script", "default_fmu_dir", "estimated_memory", "fmu_filename", "resolve_structure"]
