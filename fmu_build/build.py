"""Build the hsi-cosim FMUs with pythonfmu, one per FMU type and structure.

Every FMU carries its own copy of ``components`` under a private package name
unique to its build (``hsi_components_<stamp>``, the stamp a hash of the sources,
the type and the structure), and its script under a private module name
(``<module>_<stamp>``). The imports of the bundled files are rewritten to those
names, so an FMU runs its own code whatever else the host process has loaded:
another FMU's ``components``, an installed hsi-cosim, or an older build of itself.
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
from components.fmus import FMU_MODULES

COMPONENTS_DIR = Path(components.__file__).resolve().parent
FMU_SOURCE_DIR = COMPONENTS_DIR / "fmus"
FMU_TYPES = tuple(FMU_MODULES)
DEFAULT_FMU_DIR = Path(os.environ.get("HSI_COSIM_FMU_DIR",
                                      Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
                                      / "hsi-cosim" / "fmus"))
# Short names of the structural parameters, for file names.
STRUCTURE_KEYS = {"robots": "n", "dims": "r", "obstacles": "o", "width": "w"}
_IMPORT = re.compile(r"^(\s*(?:from|import)\s+)components\b", re.MULTILINE)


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
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"structural parameter {key!r} must be a positive integer, got {value!r}")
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
    return 30 * entries + 16_000 * variables + 8 * 12 * n * n * (r + 1)


def available_memory() -> int:
    """Bytes of memory available to a new process now (MemAvailable), or the physical memory."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")


def fmu_filename(fmu_type: str, structure: dict[str, int] | None = None) -> str:
    """E.g. SwarmController_n8_r2_o3.fmu."""
    full = resolve_structure(fmu_type, structure)
    suffix = "".join(f"_{STRUCTURE_KEYS[k]}{v}" for k, v in full.items())
    return f"{fmu_type}{suffix}.fmu"


def source_hash(components_dir: Path = COMPONENTS_DIR) -> str:
    """Hash of every file that goes into an FMU (sources and data such as traces), and of the pythonfmu version."""
    import pythonfmu

    digest = hashlib.sha256(pythonfmu.__version__.encode())
    for path in sorted(p for p in components_dir.rglob("*") if p.is_file() and "__pycache__" not in p.parts):
        digest.update(str(path.relative_to(components_dir)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _build_info(fmu_type: str, structure: dict[str, int], components_dir: Path) -> dict:
    return {"type": fmu_type, "structure": structure, "source_hash": source_hash(components_dir)}


def private_names(module: str, info: dict) -> tuple[str, str]:
    """(script module, components package) names of one build, unique to its sources, type and structure."""
    stamp = hashlib.sha256(json.dumps(info, sort_keys=True).encode()).hexdigest()[:12]
    return f"{module}_{stamp}", f"hsi_components_{stamp}"


def _is_current(path: Path, info: dict, module: str) -> bool:
    private, _ = private_names(module, info)
    try:
        with zipfile.ZipFile(path) as zf:
            stored = json.loads(zf.read(f"resources/{private}.structure.json"))
    except (OSError, KeyError, zipfile.BadZipFile, json.JSONDecodeError):
        return False
    return stored == info


def build_fmu(fmu_type: str, out_dir: Path | str = DEFAULT_FMU_DIR, structure: dict[str, int] | None = None,
              force: bool = False, components_dir: Path | str = COMPONENTS_DIR) -> Path:
    """Build one FMU (or reuse an up-to-date one) and return its path.

    ``components_dir``: the model library to bundle (another copy of ``components``, e.g. a modified one).
    """
    full = resolve_structure(fmu_type, structure)
    out_dir, components_dir = Path(out_dir), Path(components_dir)
    target = out_dir / fmu_filename(fmu_type, full)
    script = components_dir / "fmus" / f"{FMU_MODULES[fmu_type]}.py"
    return _build(script, target, _build_info(fmu_type, full, components_dir), force, components_dir)


def build_script(script: Path | str, out_dir: Path | str, force: bool = False) -> Path:
    """Build an FMU from a script of one's own whose class derives from components.fmus.slave_base.HsiSlave.

    Like the built-in FMUs, it carries its script and ``components`` under private names.
    """
    script = check_script(script).resolve()
    info = {"type": script.stem, "structure": {}, "source_hash": source_hash() + _file_hash(script)}
    return _build(script, Path(out_dir) / f"{script.stem}.fmu", info, force, COMPONENTS_DIR)


def check_script(script: Path | str) -> Path:
    """The script as a Path; raises ValueError unless it is an existing Python file."""
    path = Path(script)
    if not path.is_file() or path.suffix != ".py":
        raise ValueError(f"--script {script}: expected an existing Python file (.py)")
    return path


def _file_hash(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _build(script: Path, target: Path, info: dict, force: bool, components_dir: Path) -> Path:
    from pythonfmu import FmuBuilder

    module = script.stem
    target.parent.mkdir(parents=True, exist_ok=True)
    if not force and _is_current(target, info, module):
        return target
    private, package = private_names(module, info)
    with tempfile.TemporaryDirectory(prefix="hsi_fmu_") as tmp:
        src = Path(tmp) / "src"
        shutil.copytree(components_dir, src / package, ignore=shutil.ignore_patterns("__pycache__"))
        for path in (src / package).rglob("*.py"):
            _rewrite_imports(path, package)
        private_script = src / f"{private}.py"
        private_script.write_text(_IMPORT.sub(rf"\g<1>{package}", script.read_text()))
        structure_file = Path(tmp) / f"{private}.structure.json"
        structure_file.write_text(json.dumps(info, indent=1))
        partial = target.parent / f".partial_{os.getpid()}_{target.name}"  # concurrent builds do not collide
        # pythonfmu imports the script by module name from its folder; keep sys.path and sys.modules as they were.
        saved_path = list(sys.path)
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                FmuBuilder.build_FMU(private_script, dest=partial, project_files=[src / package, structure_file],
                                     needsExecutionTool="false", canGetAndSetFMUstate="true",
                                     canSerializeFMUstate="true")
        finally:
            sys.path[:] = saved_path
            for name in [m for m in sys.modules if m == private or m == package or m.startswith(package + ".")]:
                del sys.modules[name]  # the build's copies live in a folder that is about to go
        _strip_caches(partial)
        os.replace(partial, target)  # never leave a half-written FMU
    return target


def _rewrite_imports(path: Path, package: str) -> None:
    """Point the imports of ``components`` in one bundled file at the build's private package."""
    text = path.read_text()
    new = _IMPORT.sub(rf"\g<1>{package}", text)
    if new != text:
        path.write_text(new)


def _strip_caches(path: Path) -> None:
    """Drop byte-code caches and the nested copy of the FMU scripts' __pycache__ from the archive."""
    with zipfile.ZipFile(path) as zf:
        items = [(i, zf.read(i)) for i in zf.infolist() if "__pycache__" not in i.filename]
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        for item, data in items:
            zf.writestr(item, data)


def build_all(out_dir: Path | str = DEFAULT_FMU_DIR, robots: int = 8, dims: int = 2, obstacles: int = 3,
              width: int = 6, force: bool = False) -> list[Path]:
    """Build every FMU type for one swarm size."""
    sizes = {"robots": robots, "dims": dims, "obstacles": obstacles, "width": width}
    structures = {t: resolve_structure(t, {k: sizes[k] for k in resolve_structure(t)}) for t in FMU_TYPES}
    return [build_fmu(t, out_dir, structure, force=force) for t, structure in structures.items()]  # all checked first
