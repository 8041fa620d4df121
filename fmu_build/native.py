"""The FMU's binary for hosts without Python: ``native/*.c`` (the loader, its interpreter, its direct access),
compiled at build time with the system C compiler.

pythonfmu's export library needs a Python interpreter in its process; a native host (a C program, libcosim's
C API, the FMU Compliance Checker, OMSimulator) has none. Each FMU therefore carries our loader as
``binaries/<platform>/<modelIdentifier>.so`` and pythonfmu's library beside it as
``<modelIdentifier>_pythonfmu.so``; the loader uses the host's interpreter when there is one, or starts the
Python environment recorded in ``resources/python_environment.txt`` (this module writes it), or the one that
``HSI_COSIM_PYTHON`` names (docs/fmus.md, "Native hosts").

Where the machine has no C compiler or no Python headers, the build says so once and keeps pythonfmu's
library as the binary: such an FMU runs in Python hosts only.
"""
from __future__ import annotations

import functools
import hashlib
import os
import shutil
import site
import subprocess
import sys
import sysconfig
import tempfile
import warnings
import zipfile
from pathlib import Path

NATIVE = Path(__file__).resolve().parent / "native"
LOADER_SOURCES = tuple(NATIVE / f for f in ("loader.c", "python_env.c", "direct.c", "wrapped.c"))
LOADER_HEADERS = (NATIVE / "direct.h", NATIVE / "python_env.h")
ENVIRONMENT_FILE = "resources/python_environment.txt"
PYTHONFMU_SUFFIX = "_pythonfmu.so"
# What every FMU's bundled code imports from the environment (numba is optional: the numpy path runs without it).
REQUIRES = ("numpy", "scipy")
# nodelete: the loader's exit handler must stay mapped until exit; --no-undefined: a native host's dlopen must
# find no symbol missing (the Python API is looked up with dlsym); -s: the dynamic symbols are all a host needs.
CFLAGS = ("-shared", "-fPIC", "-O2", "-s", "-fvisibility=hidden", "-Wl,-z,nodelete", "-Wl,--no-undefined")
# binaries/ folder of the Linux build per FMI version
PLATFORM_FOLDER = {2: "binaries/linux64/", 3: "binaries/x86_64-linux/"}


def compiler() -> str | None:
    """The C compiler: $CC, else cc or gcc on PATH (None where there is none)."""
    return shutil.which(os.environ.get("CC", "")) or shutil.which("cc") or shutil.which("gcc")


def libpython() -> str:
    """The path of this interpreter's shared libpython, '' for a Python linked statically without one."""
    folder, name = sysconfig.get_config_var("LIBDIR") or "", sysconfig.get_config_var("INSTSONAME") or ""
    path = Path(folder, name)
    return str(path) if name.endswith((".so", ".so.1.0")) and path.is_file() else ""


def environment_record() -> str:
    """The text of resources/python_environment.txt: this interpreter and its environment (key=value lines)."""
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    sites = list(site.getsitepackages())
    user = site.getusersitepackages()
    if site.ENABLE_USER_SITE and user in sys.path:
        sites.append(user)
    lines = ["# The Python environment this FMU was built from (fmu_build.native; docs/fmus.md, Native hosts).",
             "# HSI_COSIM_PYTHON=<an environment's folder> points a copied FMU at another Python " + version + ".",
             f"version={version}", f"executable={sys.executable}", f"libpython={libpython()}",
             f"prefix={sys.prefix}", *(f"site={p}" for p in sites if Path(p).is_dir()),
             f"requires={','.join(REQUIRES)}"]
    return "\n".join(lines) + "\n"


def stamp() -> dict[str, str] | None:
    """What the loader of a build depends on (its source and the environment it starts), for the build stamp;
    None when no loader can be built here."""
    if loader_binary(2) is None:
        return None
    sources = b"".join(p.read_bytes() for p in (*LOADER_SOURCES, *LOADER_HEADERS))
    digest = hashlib.sha256(sources + " ".join(CFLAGS).encode()).hexdigest()[:16]
    return {"loader": digest, "python": sys.executable}


@functools.cache
def loader_binary(fmi_version: int) -> bytes | None:
    """The compiled loader for FMI 2.0 or 3.0, once per process; None (with one warning) where it cannot be built."""
    cc = compiler()
    include = Path(sysconfig.get_paths()["include"])
    why = ("no C compiler (cc, gcc or $CC)" if cc is None
           else f"no Python headers in {include}" if not (include / "Python.h").is_file() else "")
    if not why:
        with tempfile.TemporaryDirectory(prefix="hsi_loader_") as tmp:
            out = Path(tmp) / "loader.so"
            command = [cc, *CFLAGS, f"-DHSI_FMI_VERSION={fmi_version}", f"-I{include}", *map(str, LOADER_SOURCES),
                       "-o", str(out), "-ldl", "-lpthread"]
            done = subprocess.run(command, capture_output=True, text=True)
            if done.returncode == 0:
                return out.read_bytes()
            why = f"{cc} failed: {done.stderr.strip().splitlines()[-1] if done.stderr.strip() else done.returncode}"
    warnings.warn(f"fmu_build: the FMUs' native loader cannot be built ({why}); they keep pythonfmu's binary "
                  "and run in Python hosts only (docs/fmus.md, Native hosts)", RuntimeWarning, stacklevel=2)
    return None


def install(items: list[tuple[zipfile.ZipInfo, bytes]], fmi_version: int) -> list[tuple[zipfile.ZipInfo, bytes]]:
    """An FMU archive's (zip entry or name, data) list with the loader in place of pythonfmu's Linux binary.

    pythonfmu's library is renamed <modelIdentifier>_pythonfmu.so beside the loader, and the environment
    record added to the resources. Unchanged where no loader can be built.
    """
    loader = loader_binary(fmi_version)
    if loader is None:
        return items
    folder = PLATFORM_FOLDER[fmi_version]
    out: list[tuple[zipfile.ZipInfo, bytes]] = []
    for item, data in items:
        if item.filename.startswith(folder) and item.filename.endswith(".so"):
            out.append((_renamed(item, item.filename[:-3] + PYTHONFMU_SUFFIX), data))
            out.append((item, loader))
        else:
            out.append((item, data))
    out.append((_renamed(items[0][0], ENVIRONMENT_FILE), environment_record().encode()))
    return out


def _renamed(item: zipfile.ZipInfo, name: str) -> zipfile.ZipInfo:
    copy = zipfile.ZipInfo(name, item.date_time)
    copy.external_attr, copy.compress_type = item.external_attr, item.compress_type
    return copy
