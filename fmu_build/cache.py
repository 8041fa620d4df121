"""The FMU cache: what ``hsi-cosim build --prune`` removes.

The cache holds one file per FMU type, structure and FMI version (``fmu_filename``), rebuilt in place when
the sources change, so each structure keeps only its newest build. What piles up besides is removed by
``prune``: builds whose sources are no longer this installation's (an FMU that ``build_fmu`` would rebuild),
FMUs with start values fixed at build time (``_s<hash>``; an export now builds those in its own temporary
folder, older versions left them here), files that are not our builds, and partial files of builds that died.
"""
from __future__ import annotations

import json
import os
import re
import zipfile
from pathlib import Path

from fmu_build.build import FMU_TYPES, _build_info, source_hash

_PARTIAL = re.compile(r"^\.partial_(\d+)_")


def _info(path: Path) -> dict | None:
    """The build record an FMU of ours carries (resources/<private>.structure.json), or None."""
    try:
        with zipfile.ZipFile(path) as zf:
            name = next(n for n in zf.namelist() if n.startswith("resources/") and n.endswith(".structure.json"))
            return json.loads(zf.read(name))
    except (OSError, StopIteration, zipfile.BadZipFile, json.JSONDecodeError, UnicodeDecodeError):
        return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def stale(out_dir: Path | str) -> list[Path]:
    """The files of an FMU folder that ``prune`` would remove (sorted)."""
    hashes: dict[int, str] = {}
    found = []
    for path in sorted(Path(out_dir).glob("*")):
        if not path.is_file():
            continue
        partial = _PARTIAL.match(path.name)
        if partial:
            if not _alive(int(partial.group(1))):
                found.append(path)
            continue
        if path.suffix != ".fmu":
            continue
        info = _info(path)
        if info is None or info.get("type") not in FMU_TYPES or "start" in info:
            found.append(path)
            continue
        version = info.get("fmi_version", 2)
        hashes.setdefault(version, source_hash(fmi_version=version))
        if info != _build_info(info["type"], info["structure"], hashes[version], version):
            found.append(path)
    return found


def prune(out_dir: Path | str) -> tuple[list[Path], int]:
    """Remove the stale files of an FMU folder; returns them and the bytes freed."""
    removed, freed = [], 0
    for path in stale(out_dir):
        size = path.stat().st_size
        path.unlink(missing_ok=True)
        removed.append(path)
        freed += size
    return removed, freed
