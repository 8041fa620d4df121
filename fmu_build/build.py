"""Build the hsi-cosim FMUs with pythonfmu (FMI 2.0) or pythonfmu3 (FMI 3.0), one per FMU type and structure.

Every FMU carries its own copy of ``components`` under a private package name
unique to its build (``hsi_components_<stamp>``, the stamp a hash of the sources,
the type and the structure), and its script under a private module name
(``<module>_<stamp>``). The imports of the bundled files are rewritten to those
names, so an FMU runs its own code whatever else the host process has loaded:
another FMU's ``components``, an installed hsi-cosim, or an older build of itself.

An FMI 3.0 build bundles the same script and library; its copy of the script
imports its base class from ``slave_base3`` instead of ``slave_base``. A build
may also fix start values (a scenario's parameters, see ``ssp_write``): they
become the modelDescription's start values, so a host that applies no
parameter bindings still simulates the scenario.
"""
from __future__ import annotations

import contextlib
import hashlib
import importlib
import io
import json
import os
import re
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path

import components
from components.compiled import cache_home
from components.fmus import FMU_MODULES
from components.fmus.pythonfmu_contract import RELEASES
from components.tasks import BLOCK
from fmu_build import manifest, native

COMPONENTS_DIR = Path(components.__file__).resolve().parent
FMU_SOURCE_DIR = COMPONENTS_DIR / "fmus"
FMU_TYPES = tuple(FMU_MODULES)
FMU_DIR_VARIABLE = "HSI_COSIM_FMU_DIR"


def default_fmu_dir() -> Path:
    """The FMU folder: $HSI_COSIM_FMU_DIR, else ~/.cache/hsi-cosim/fmus; ValueError for a variable that is set
    but empty (which would build into the working folder) or that names something other than a folder."""
    value = os.environ.get(FMU_DIR_VARIABLE)
    if value is None:
        return cache_home() / "fmus"
    if not value.strip():
        raise ValueError(f"${FMU_DIR_VARIABLE} is set but empty; expected the folder for the built FMUs (unset it "
                         "for ~/.cache/hsi-cosim/fmus)")
    path = Path(value).expanduser()
    if path.exists() and not path.is_dir():
        raise ValueError(f"${FMU_DIR_VARIABLE} = {value[:60]!r} is not a folder")
    return path
# Short names of the structural parameters, for file names.
STRUCTURE_KEYS = {"robots": "n", "dims": "r", "obstacles": "o", "width": "w", "jacobian": "j"}
# Structural switches, 0 or 1 (e.g. the swarm loop's interface Jacobian K_r): left out of file names when 0.
STRUCTURE_FLAGS = ("jacobian",)
_IMPORT = re.compile(r"^(\s*(?:from|import)\s+)components\b", re.MULTILINE)
FMI_VERSIONS = (2, 3)
MAX_STRUCTURE = 100_000  # robots, coordinates, obstacles or channel width: what an interface is built for at all


class UnsupportedLibrary(ValueError):
    """The installed pythonfmu (or pythonfmu3) is not the release the FMUs are built for."""


def check_library(fmi_version: int) -> None:
    """Raise UnsupportedLibrary, in one line, where the installed library is not the supported release."""
    name, supported = RELEASES[fmi_version]  # whose internals the FMUs rely on (pythonfmu_contract)
    installed = importlib.import_module(name).__version__
    if installed != supported:
        raise UnsupportedLibrary(f"{name} {installed} is installed; hsi-cosim's FMI {fmi_version}.0 FMUs are built "
                                 f"on {name} {supported}, whose internals they rely on: pip install "
                                 f"{name}=={supported}")


def _slave_class(fmu_type: str) -> type:
    if fmu_type not in FMU_MODULES:
        raise KeyError(f"unknown FMU type {fmu_type!r}; known: {', '.join(FMU_TYPES)}")
    module = importlib.import_module(f"components.fmus.{FMU_MODULES[fmu_type]}")
    return getattr(module, fmu_type)


def resolve_structure(fmu_type: str, structure: dict[str, int] | None = None) -> dict[str, int]:
    """The full structure of an FMU type: its defaults updated by ``structure``.

    Raises ValueError for a key the type does not have or a value that is not a positive integer.
    """
    defaults = dict(_slave_class(fmu_type).STRUCTURE)
    for key, value in (structure or {}).items():
        if key not in defaults:
            known = ", ".join(defaults) or "none"
            raise ValueError(f"{fmu_type} has no structural parameter {key!r} (it has: {known})")
        if key in STRUCTURE_FLAGS:
            if isinstance(value, bool) or value not in (0, 1):
                raise ValueError(f"structural switch {key!r} must be 0 or 1, got {value!r}")
        elif isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"structural parameter {key!r} must be a positive integer, got {value!r}")
        if value > MAX_STRUCTURE:
            raise ValueError(f"structural parameter {key!r} is at most {MAX_STRUCTURE}, got {value}")
        defaults[key] = value
    return defaults


def estimated_memory(fmu_type: str, structure: dict[str, int] | None = None) -> int:
    """Bytes that building and running one FMU of this type and structure needs, roughly (an upper estimate).

    Measured on the SwarmController (512 and 2048 robots): about 30 bytes per ModelStructure
    dependency entry while building and reading the modelDescription, about 16 kB per scalar
    variable, and for a swarm law some dozen n x n x (r + 1) arrays of doubles.
    """
    full = resolve_structure(fmu_type, structure)
    variables, entries = _slave_class(fmu_type).description_size(full)
    n, r = full.get("robots", 0), full.get("dims", 0)
    return 30 * entries + 16_000 * variables + 8 * 12 * min(n, BLOCK) * n * (r + 1)


def available_memory() -> int:
    """Bytes of memory available to a new process now (MemAvailable), or the physical memory."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def fmu_filename(fmu_type: str, structure: dict[str, int] | None = None, fmi_version: int = 2,
                 start: dict[str, float | str] | None = None) -> str:
    """E.g. SwarmController_n8_r2_o3.fmu; SwarmController_n8_r2_o3_fmi3.fmu for FMI 3.0; a suffix _s<hash> for
    start values fixed at build time."""
    full = resolve_structure(fmu_type, structure)
    suffix = "".join(f"_{STRUCTURE_KEYS[k]}{v}" for k, v in full.items() if v or k not in STRUCTURE_FLAGS)
    if fmi_version == 3:
        suffix += "_fmi3"
    if start:
        suffix += "_s" + hashlib.sha256(json.dumps(start, sort_keys=True).encode()).hexdigest()[:10]
    return f"{fmu_type}{suffix}.fmu"


def _check_version(fmi_version: int) -> None:
    if fmi_version not in FMI_VERSIONS:
        raise ValueError(f"FMI version must be 2 or 3, got {fmi_version!r}")


def source_hash(components_dir: Path = COMPONENTS_DIR, fmi_version: int = 2) -> str:
    """Hash of every file that goes into an FMU (sources and data such as traces), and of the version of
    pythonfmu (FMI 2.0) or pythonfmu3 (FMI 3.0)."""
    library = importlib.import_module("pythonfmu" if fmi_version == 2 else "pythonfmu3")
    digest = hashlib.sha256(library.__version__.encode())
    for path in sorted(p for p in components_dir.rglob("*") if p.is_file() and "__pycache__" not in p.parts):
        digest.update(str(path.relative_to(components_dir)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _build_info(fmu_type: str, structure: dict[str, int], source: str, fmi_version: int = 2,
                start: dict[str, float | str] | None = None) -> dict:
    info = {"type": fmu_type, "structure": structure, "source_hash": source, "layout": LAYOUT}
    if fmi_version != 2:
        info["fmi_version"] = fmi_version
    if start:
        info["start"] = dict(start)
    loader = native.stamp()
    if loader:
        info["native"] = loader
    return info


def private_names(module: str, info: dict) -> tuple[str, str]:
    """(script module, components package) names of one build, unique to its sources, type and structure."""
    stamp = hashlib.sha256(json.dumps(info, sort_keys=True).encode()).hexdigest()[:12]
    return f"{module}_{stamp}", f"hsi_components_{stamp}"


def _info_of(path: Path) -> dict | None:
    """The build record an FMU of ours carries (resources/<private>.structure.json), or None."""
    try:
        with zipfile.ZipFile(path) as zf:
            name = next(n for n in zf.namelist() if n.startswith("resources/") and n.endswith(".structure.json"))
            return json.loads(zf.read(name))
    except (OSError, StopIteration, zipfile.BadZipFile, json.JSONDecodeError, UnicodeDecodeError):
        return None


def _is_current(path: Path, info: dict, module: str) -> bool:
    private, _ = private_names(module, info)
    try:
        with zipfile.ZipFile(path) as zf:
            stored = json.loads(zf.read(f"resources/{private}.structure.json"))
    except (OSError, KeyError, zipfile.BadZipFile, json.JSONDecodeError):
        return False
    return stored == info


def build_fmu(fmu_type: str, out_dir: Path | str | None = None, structure: dict[str, int] | None = None,
              force: bool = False, components_dir: Path | str = COMPONENTS_DIR, fmi_version: int = 2,
              start: dict[str, float | str] | None = None) -> Path:
    """Build one FMU (or reuse an up-to-date one) and return its path.

    ``components_dir``: the model library to bundle (another copy of ``components``, e.g. a modified one).
    ``fmi_version``: 2 (pythonfmu) or 3 (pythonfmu3). ``start``: start values by scalar name (e.g. "q_r[3]"),
    fixed in the FMU; unknown names raise ValueError.
    """
    _check_version(fmi_version)
    full = resolve_structure(fmu_type, structure)
    if start:
        known = {e for v in _slave_class(fmu_type).interface(full) if v.causality in ("parameter", "input")
                 for e in v.elements}
        unknown = sorted(set(start) - known)
        if unknown:
            raise ValueError(f"{fmu_type} has no parameter or input {unknown[0]!r}")
    out_dir, components_dir = Path(out_dir or default_fmu_dir()), Path(components_dir)
    target = out_dir / fmu_filename(fmu_type, full, fmi_version, start)
    script = components_dir / "fmus" / f"{FMU_MODULES[fmu_type]}.py"
    info = _build_info(fmu_type, full, source_hash(components_dir, fmi_version), fmi_version, start)
    return _build(script, target, info, force, components_dir)


def build_script(script: Path | str, out_dir: Path | str, force: bool = False, fmi_version: int = 2) -> Path:
    """Build an FMU from a script of one's own whose class derives from components.fmus.slave_base.HsiSlave.

    Like the built-in FMUs, it carries its script and ``components`` under private names.
    """
    _check_version(fmi_version)
    script = check_script(script).resolve()
    info = _build_info(script.stem, {}, source_hash(fmi_version=fmi_version) + _file_hash(script), fmi_version)
    name = f"{script.stem}.fmu" if fmi_version == 2 else f"{script.stem}_fmi{fmi_version}.fmu"
    return _build(script, Path(out_dir) / name, info, force, COMPONENTS_DIR)


def check_script(script: Path | str) -> Path:
    """The script as a Path; raises ValueError unless it is an existing Python file."""
    path = Path(script)
    if not path.is_file() or path.suffix != ".py":
        raise ValueError(f"--script {script}: expected an existing Python file (.py)")
    return path


def _file_hash(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


# Appended to an FMI 2.0 build's script: pythonfmu 0.7.0 re-runs the script at every instantiation and then
# releases a reference to its globals that it never took; the appended line, run then too, takes one.
_KEEP_GLOBALS = "\nfrom components.fmus.slave_base import keep_globals\nkeep_globals(globals())\n"
# An FMI 2.0 build's script is an entry that imports the model class from the model's own module: pythonfmu
# 0.7.0 runs the script again at every instantiation and keeps what its findClass made of every class that run
# binds (the list of its __mro__, a bytes copy of each entry's repr and of its name), so a script that defined
# the class would make (and keep) a new class, its functions and docstrings, at every instantiation (16.4 kB
# each); the entry binds a stand-in named M then instead, and pythonfmu takes M, the model class, from the
# module (components/fmus/slave_base.py, _EntryStandIn).
_ENTRY = ('"""hsi-cosim: the FMU\'s entry, run again by pythonfmu at every fmi2Instantiate (fmu_build/build.py)."""\n'
          "from components.fmus.slave_base import entry_class\n"
          "if locals() is globals():  # imported: the model class, from its module, also as M\n"
          "    from components.{model} import {cls}\n"
          "    M = {cls}\n"
          "else:  # pythonfmu's run, with locals of its own: a stand-in named M (it takes M from the module)\n"
          "    M = entry_class()\n")
_MODEL_CLASS = re.compile(r"^class\s+(\w+)\s*\(\s*Fmi2Slave\s*\)\s*:", re.MULTILINE)
LAYOUT = 3  # of an FMU's files (2: the FMI 2.0 entry and its model module; 3: its stand-in M); in the build record
_BASE_IMPORT = re.compile(r"^(\s*from\s+components\.fmus\.)slave_base(\s+import\b)", re.MULTILINE)


def fmi3_script(text: str, script: Path | str = "script") -> str:
    """An FMU script's text for an FMI 3.0 build: its imports of slave_base from slave_base3, and its base class
    named Fmi3Slave (pythonfmu3's loader finds "class X(Fmi3Slave):"). Raises ValueError for a script whose class
    does not derive from slave_base's HsiSlave imported as Fmi2Slave."""
    if "HsiSlave as Fmi2Slave" not in text:
        raise ValueError(f"{script}: an FMI 3.0 build needs a class deriving from components.fmus.slave_base's "
                         "HsiSlave, imported as Fmi2Slave")
    text = re.sub(r"(HsiSlave as Fmi2Slave)\s*#.*$", r"\1", text, flags=re.MULTILINE)  # pythonfmu3's loader
    return re.sub(r"\bFmi2Slave\b", "Fmi3Slave", _BASE_IMPORT.sub(r"\g<1>slave_base3\g<2>", text))  # would read it


def _build(script: Path, target: Path, info: dict, force: bool, components_dir: Path) -> Path:
    fmi3 = info.get("fmi_version", 2) == 3
    check_library(3 if fmi3 else 2)
    if fmi3:
        from pythonfmu3 import FmuBuilder
    else:
        from pythonfmu import FmuBuilder

    module = script.stem
    target.parent.mkdir(parents=True, exist_ok=True)
    if not force and _is_current(target, info, module):
        return target
    private, package = private_names(module, info)
    with tempfile.TemporaryDirectory(prefix=f"hsi_fmu_{os.getpid()}_") as tmp:
        src = Path(tmp) / "src"
        shutil.copytree(components_dir, src / package, ignore=shutil.ignore_patterns("__pycache__"))
        for path in (src / package).rglob("*.py"):
            _rewrite_imports(path, package)
        private_script = src / f"{private}.py"
        text = fmi3_script(script.read_text(), script) if fmi3 else script.read_text()
        classes = _MODEL_CLASS.findall(text)
        if not fmi3 and len(classes) == 1:  # the model in a module of its own, the script its entry
            # the same name inside the package: the model reads <private>.structure.json by its module's name
            (src / package / f"{private}.py").write_text(_IMPORT.sub(rf"\g<1>{package}", text))
            text = _ENTRY.format(model=private, cls=classes[0])
        if not fmi3:
            text += _KEEP_GLOBALS
        private_script.write_text(_IMPORT.sub(rf"\g<1>{package}", text))
        structure_file = Path(tmp) / f"{private}.structure.json"
        structure_file.write_text(json.dumps(info, indent=1))
        partial = manifest.partial_name(target)
        manifest.begin(partial)  # recorded before it is written: a build that dies leaves only what prune knows
        # pythonfmu imports the script by module name from its folder; keep sys.path and sys.modules as they were.
        saved_path = list(sys.path)
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                if fmi3:  # pythonfmu3 writes <modelIdentifier>.fmu into a folder; the modelDescription is ours
                    built = FmuBuilder.build_FMU(private_script, dest=Path(tmp) / "out",
                                                 project_files=[src / package, structure_file])
                    os.replace(built, partial)
                else:
                    FmuBuilder.build_FMU(private_script, dest=partial, project_files=[src / package, structure_file],
                                         needsExecutionTool="false", canGetAndSetFMUstate="true",
                                         canSerializeFMUstate="true")
            _finish_archive(partial, info.get("fmi_version", 2))
            manifest.finish(partial, target)  # never leave a half-written FMU
        finally:
            sys.path[:] = saved_path
            for name in [m for m in sys.modules if m == private or m == package or m.startswith(package + ".")]:
                del sys.modules[name]  # the build's copies live in a folder that is about to go
            if partial.exists():  # a build that failed
                partial.unlink()
    return target


def _rewrite_imports(path: Path, package: str) -> None:
    """Point the imports of ``components`` in one bundled file at the build's private package."""
    text = path.read_text()
    new = _IMPORT.sub(rf"\g<1>{package}", text)
    if new != text:
        path.write_text(new)


def _finish_archive(path: Path, fmi_version: int) -> None:
    """Drop byte-code caches and the nested copy of the FMU scripts' __pycache__ from the archive, and put the
    native loader in front of pythonfmu's Linux binary (fmu_build.native)."""
    with zipfile.ZipFile(path) as zf:
        items = [(i, zf.read(i)) for i in zf.infolist() if "__pycache__" not in i.filename]
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for item, data in native.install(items, fmi_version):
            zf.writestr(item, data)


def build_all(out_dir: Path | str | None = None, robots: int | None = None, dims: int | None = None,
              obstacles: int | None = None, width: int | None = None, force: bool = False,
              fmi_version: int = 2) -> list[Path]:
    """Build every FMU type for one swarm size (a size not given: each type's default, its STRUCTURE)."""
    _check_version(fmi_version)
    out_dir = Path(out_dir or default_fmu_dir())
    given = {k: v for k, v in {"robots": robots, "dims": dims, "obstacles": obstacles, "width": width}.items()
             if v is not None}
    structures = {t: resolve_structure(t, {k: v for k, v in given.items() if k in resolve_structure(t)})
                  for t in FMU_TYPES}
    return [build_fmu(t, out_dir, structure, force=force, fmi_version=fmi_version)  # all checked first
            for t, structure in structures.items()]
