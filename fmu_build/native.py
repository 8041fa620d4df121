"""The FMU's binary for hosts without Python: ``native/*.c`` (the loader, its interpreter, its direct access),
compiled at build time with the system C compiler.

pythonfmu's export library needs a Python interpreter in its process; a native host (a C program, libcosim's
C API, the FMU Compliance Checker, OMSimulator) has none. Each FMU therefore carries our loader as
``binaries/<platform>/<modelIdentifier>.so`` and pythonfmu's library beside it as
``<modelIdentifier>_pythonfmu.so``; the loader uses the host's interpreter when there is one, or starts the
Python environment recorded in ``resources/python_environment.txt`` (this module writes it), or the one that
``HSI_COSIM_PYTHON`` names (docs/fmus.md, "Native hosts").

Where the machine has no C compiler or no Python headers, the build says so once and keeps pythonfmu's
library as the binary: such an FMU runs in Python hosts only. The compiled loader is kept in
``~/.cache/hsi-cosim/loader`` under a name that hashes its sources, the flags, the compiler and the Python
headers, so it is compiled once per change, not once per process (the compiler's own temporaries go into
a working folder that is removed with it).
"""
from __future__ import annotations

import functools
import hashlib
import os
import re
import shutil
import site
import subprocess
import sys
import sysconfig
import tempfile
import warnings
import zipfile
from pathlib import Path

from components.compiled import cache_home
from components.fmus.pythonfmu_contract import RELEASES

NATIVE = Path(__file__).resolve().parent / "native"
# the loader (in process), then the out-of-process mode: the host's half (remote*), the worker's (worker*)
LOADER_SOURCES = tuple(NATIVE / f for f in (
    "loader.c", "python_env.c", "python_record.c", "direct.c", "wrapped.c",
    "channel.c", "spawn.c", "remote.c", "remote_instance.c", "remote_shapes.c", "remote_fmi2.c", "remote_fmi3.c",
    "worker.c", "worker2.c", "worker3.c"))
LOADER_HEADERS = tuple(NATIVE / f for f in (
    "direct.h", "python_env.h", "python_record.h", "fmi.h", "forward.h", "pythonfmu_contract.h",
    "channel.h", "wire.h", "spawn.h", "remote.h", "remote_link.h", "remote_record.h", "worker.h"))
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


def executable() -> str:
    """This interpreter under one name whichever started it (``python``, ``python3``, a console script's):
    python<X.Y> of the same folder where there is one, so that the environment record, and with it the build
    stamp, does not change with the command that ran the build."""
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    folder = Path(sys.executable).parent
    for name in (f"python{version}", "python3", "python"):
        if (folder / name).is_file():
            return str(folder / name)
    return sys.executable


def environment_record() -> str:
    """The text of resources/python_environment.txt: this interpreter and its environment (key=value lines)."""
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    sites = list(site.getsitepackages())
    user = site.getusersitepackages()
    if site.ENABLE_USER_SITE and user in sys.path:
        sites.append(user)
    lines = ["# The Python environment this FMU was built from (fmu_build.native; docs/fmus.md, Native hosts).",
             "# HSI_COSIM_PYTHON=<an environment's folder> points a copied FMU at another Python " + version + ".",
             f"version={version}", f"executable={executable()}", f"libpython={libpython()}",
             f"prefix={sys.prefix}", *(f"site={p}" for p in sites if Path(p).is_dir()),
             f"requires={','.join(REQUIRES)}"]
    return "\n".join(lines) + "\n"


def stamp() -> dict[str, str] | None:
    """What the loader of a build depends on, for the build stamp: its sources and flags, and the environment
    record it carries (the Python it starts); None when no loader can be built here."""
    if loader_binary(2) is None:
        return None
    return {"loader": _digest(2)[:16], "environment": hashlib.sha256(environment_record().encode()).hexdigest()[:16]}


def _include() -> Path:
    return Path(sysconfig.get_paths()["include"])


def _fmi_headers() -> Path:
    """The FMI standard's headers (fmi2Functions.h, fmi3Functions.h), as FMPy ships them."""
    import fmpy

    return Path(fmpy.__file__).parent / "c-code"


def _defines(fmi_version: int) -> list[str]:
    """The FMI version and the pythonfmu release the loader is built for (fmu_build/native/pythonfmu_contract.h)."""
    library, release = RELEASES[fmi_version]
    return [f"-DHSI_FMI_VERSION={fmi_version}", f'-DHSI_LIBRARY="{library}"', f'-DHSI_LIBRARY_RELEASE="{release}"']


def _digest(fmi_version: int) -> str:
    """The hash of everything a compiled loader depends on: sources, flags, the compiler, the Python headers."""
    headers = sorted(_fmi_headers().glob("fmi[23]*.h"))
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in (*LOADER_SOURCES, *LOADER_HEADERS, *headers)))
    cc = compiler() or ""
    info = os.stat(cc) if cc else None
    digest.update(" ".join([*CFLAGS, *_defines(fmi_version), os.path.realpath(cc) if cc else "",
                            f"{info.st_size}:{info.st_mtime_ns}" if info else "", str(_include()),
                            sys.version]).encode())
    return digest.hexdigest()


def cache_folder() -> Path:
    return cache_home() / "loader"


def cached_name(fmi_version: int) -> str:
    """The file name of this installation's compiled loader for FMI 2.0 or 3.0 in the cache."""
    return f"loader_{_digest(fmi_version)[:24]}_fmi{fmi_version}.so"


@functools.cache
def loader_binary(fmi_version: int) -> bytes | None:
    """The compiled loader for FMI 2.0 or 3.0: from the cache, else compiled (once per process where the cache
    cannot be written); None (with one warning) where it cannot be built."""
    cached = cache_folder() / cached_name(fmi_version)
    try:
        return cached.read_bytes()
    except OSError:
        pass
    cc = compiler()
    include = _include()
    why = ("no C compiler (cc, gcc or $CC)" if cc is None
           else f"no Python headers in {include}" if not (include / "Python.h").is_file() else "")
    if not why:
        with tempfile.TemporaryDirectory(prefix=f"hsi_loader_{os.getpid()}_") as tmp:
            out = Path(tmp) / "loader.so"
            command = [cc, *CFLAGS, *_defines(fmi_version), f"-I{include}", f"-I{_fmi_headers()}",
                       *map(str, LOADER_SOURCES),
                       "-o", str(out), "-ldl", "-lpthread"]
            # the compiler's temporaries in our folder too: a compile killed midway leaves nothing elsewhere
            done = subprocess.run(command, capture_output=True, text=True, env={**os.environ, "TMPDIR": tmp})
            if done.returncode == 0:
                binary = out.read_bytes()
                _keep(cached, binary)
                return binary
            lines = done.stderr.strip().splitlines()  # the first error says why; the last is often a caret
            why = f"{cc} failed: {next((x for x in lines if 'error' in x), lines[-1]) if lines else done.returncode}"
    warnings.warn(f"fmu_build: the FMUs' native loader cannot be built ({why}); they keep pythonfmu's binary "
                  "and run in Python hosts only (docs/fmus.md, Native hosts)", RuntimeWarning, stacklevel=2)
    return None


def _keep(path: Path, binary: bytes) -> None:
    """Put a compiled loader into the cache (written whole; a cache that cannot be written is passed over)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(f".{path.name}.{os.getpid()}.partial")
        partial.write_bytes(binary)
        os.replace(partial, path)
    except OSError:
        pass


def install(items: list[tuple[zipfile.ZipInfo, bytes]], fmi_version: int) -> list[tuple[zipfile.ZipInfo, bytes]]:
    """An FMU archive's (zip entry or name, data) list with the loader in place of pythonfmu's Linux binary.

    pythonfmu's library is renamed <modelIdentifier>_pythonfmu.so beside the loader, and the environment
    record added to the resources. Where no loader can be built, unchanged but for the modelDescription, which
    then claims no input or output derivatives (pythonfmu's own library serves neither).
    """
    loader = loader_binary(fmi_version)
    if loader is None:
        return [(item, re.sub(rb'maxOutputDerivativeOrder="\d+"', b'maxOutputDerivativeOrder="0"', data.replace(
                    b'canInterpolateInputs="true"', b'canInterpolateInputs="false"'))
                 if item.filename == "modelDescription.xml" else data) for item, data in items]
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
