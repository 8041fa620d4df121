"""A sweep's result store: each case's metrics saved as soon as the case finishes, so that a sweep run again
after a crash (even SIGKILL) runs only the cases it has no result for.

A case's key is the SHA-256 of everything its result depends on: the case's fully resolved scenario (with its
FMUs named by their content's hash, so the FMU build stamps are in it), the sweep's metric settings, the store's
format and hsi-cosim's version. Entries are files ``<out>/cases/<key>.json``, written whole (a temporary file
renamed). An entry that cannot be read, is of another format or version, or does not name its key is
ignored (and said once), never trusted.
"""
from __future__ import annotations

import hashlib
import json
import os
import sys
from pathlib import Path
from typing import Any

from hsi_cosim import __version__

FORMAT = 1


def case_key(raw: dict[str, Any], settings: dict[str, Any]) -> str:
    text = json.dumps({"scenario": raw, "settings": settings, "format": FORMAT, "version": __version__},
                      sort_keys=True, allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()


class Store:
    """The finished cases of a sweep, in ``folder`` (created at the first save)."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.ignored: list[str] = []

    def load(self, key: str) -> dict[str, Any] | None:
        path = self.folder / f"{key}.json"
        if not path.is_file():
            return None
        try:
            entry = json.loads(path.read_text())
            if entry.get("format") == FORMAT and entry.get("version") == __version__ and entry.get("key") == key \
                    and isinstance(entry.get("result"), dict):
                return entry["result"]
        except (OSError, ValueError, AttributeError):
            pass
        self.ignored.append(path.name)
        return None

    def save(self, key: str, result: dict[str, Any]) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        partial = self.folder / f".{key}.{os.getpid()}.partial"
        partial.write_text(json.dumps({"format": FORMAT, "version": __version__, "key": key, "result": result}))
        os.replace(partial, self.folder / f"{key}.json")

    def report(self) -> None:
        """One line for the entries that were ignored, if any."""
        if self.ignored:
            print(f"hsi-cosim: warning: {self.folder}: {len(self.ignored)} stored case results unreadable or from "
                  f"another version (e.g. {self.ignored[0]}); those cases run again", file=sys.stderr)
