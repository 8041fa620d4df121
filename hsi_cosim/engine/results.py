"""Result files: results.csv (FMI cross-check CSV, readable by fmpy.util.read_csv) and summary.json."""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np


def write_csv(path: Path, times: np.ndarray, columns: list[str], values: np.ndarray) -> None:
    header = ",".join(f'"{c}"' for c in ["time", *columns])
    data = np.column_stack([times, values]) if len(times) else np.zeros((0, len(columns) + 1))
    tmp = path.with_suffix(".csv.tmp")
    np.savetxt(tmp, data, delimiter=",", header=header, comments="", fmt="%.12g")
    os.replace(tmp, path)


def write_json(path: Path, content: dict[str, Any]) -> None:
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(content, indent=2, allow_nan=False, default=float) + "\n")
    os.replace(tmp, path)
