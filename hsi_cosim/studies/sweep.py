"""Parameter sweeps on Dask: one co-simulation run per case, metrics collected into sweep.csv.

A sweep file names a base scenario, values set in every case ("set") and the
values to vary, as a grid (every combination) or a list of cases. Keys are
those of ``hsi_cosim.scenario.overrides`` ("instance.parameter",
"instance.structure.key" or "experiment.field"), applied as a command-line
option would be. The FMUs of every case are built
once, here, and reach the workers as bytes with the tasks (scattered once), so a
worker needs only the installed hsi-cosim package. Each case runs in a worker
process (pythonfmu FMUs share one interpreter per process, so threads would
serialize). A failing case is recorded with its message; the sweep goes on.
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import os
import stat
import tempfile
import time
from pathlib import Path
from typing import Any

import jsonschema

from hsi_cosim.errors import InputError
from hsi_cosim.scenario.jsonfile import read_json
from hsi_cosim.scenario.overrides import apply as apply_overrides

SWEEP_SCHEMA = {
    "type": "object",
    "additionalProperties": False,
    "required": ["name", "base"],
    "properties": {
        "name": {"type": "string"},
        "description": {"type": "string"},
        "base": {"type": "string"},
        "grid": {"type": "object", "additionalProperties": {"type": "array", "minItems": 1}},
        "cases": {"type": "array", "items": {"type": "object"}},
        "set": {"type": "object"},
        "settle_tolerance": {"type": "number", "exclusiveMinimum": 0},
    },
}
METRICS = ("final_tracking_error", "peak_tracking_error", "settled", "min_obstacle_clearance",
           "min_inter_robot_distance", "wall_time_s", "time_reached", "error")


def load_cases(path: Path) -> tuple[dict[str, Any], dict[str, Any], list[dict[str, Any]]]:
    """(sweep spec, base scenario dict, cases); raises InputError."""
    source = str(path)
    spec = read_json(path)
    if not isinstance(spec, dict):
        raise InputError(source, "", f"expected a JSON object (a sweep), got {type(spec).__name__}")
    errors = list(jsonschema.Draft202012Validator(SWEEP_SCHEMA).iter_errors(spec))
    if errors:
        e = errors[0]
        raise InputError(source, ".".join(map(str, e.absolute_path)), e.message)
    if ("grid" in spec) == ("cases" in spec):
        raise InputError(source, "", "give either 'grid' or 'cases'")
    base_path = (path.parent / spec["base"]).resolve()
    base = read_json(base_path, f"{source}: base {base_path}")
    if not isinstance(base, dict):
        raise InputError(source, "base", f"{base_path} is not a scenario (a JSON object)")
    if "grid" in spec:
        keys = list(spec["grid"])
        cases = [dict(zip(keys, values)) for values in itertools.product(*spec["grid"].values())]
    else:
        cases = spec["cases"]
    apply_overrides(base, spec.get("set", {}), f"{source}: set")  # applied to every case
    for k, case in enumerate(cases):
        apply_overrides(copy.deepcopy(base), case, f"{source}: case {k}")
    return spec, {"raw": base, "dir": str(base_path.parent), "source": str(base_path)}, cases


def prepare(base: dict[str, Any], cases: list[dict[str, Any]], fmu_dir: str | None) -> tuple[list[dict], dict]:
    """Validate every case here (building its FMUs); return the case scenarios with FMU file names, and the FMUs."""
    from hsi_cosim.paper.system import check_start
    from hsi_cosim.scenario.loader import check_initialization, from_dict

    blobs: dict[str, bytes] = {}
    prepared = []
    for case in cases:
        raw = apply_overrides(copy.deepcopy(base["raw"]), case, base["source"])
        sc = from_dict(raw, base["source"], Path(base["dir"]), None, fmu_dir)
        check_initialization(sc)
        check_start(sc)
        for setup in sc.instances:
            data = Path(setup.path).read_bytes()
            name = blob_name(data, Path(setup.path).name)
            blobs[name] = data
            spec = raw["instances"][setup.name]
            spec["fmu"] = name
            spec.pop("structure", None)
        prepared.append(raw)
    return prepared, blobs


def blob_name(data: bytes, filename: str) -> str:
    """The content address of an FMU: its SHA-256, then its file name."""
    return f"{hashlib.sha256(data).hexdigest()}_{filename}"


def fmu_cache(blobs: dict[str, bytes]) -> Path:
    """Worker side: the FMUs written into a folder only this user can write, each verified by its hash.

    A file already there is used only if its content hashes to its name; anything else is replaced.
    """
    folder = Path(tempfile.gettempdir()) / f"hsi-cosim-sweep-fmus-{os.getuid()}"
    folder.mkdir(mode=0o700, exist_ok=True)
    info = folder.lstat()
    if stat.S_ISLNK(info.st_mode) or info.st_uid != os.getuid() or info.st_mode & 0o022:
        raise PermissionError(f"{folder} is not a folder of this user's alone; remove it")
    for name, data in blobs.items():
        target = folder / name
        digest = name.split("_", 1)[0]
        if hashlib.sha256(data).hexdigest() != digest:
            raise ValueError(f"FMU {name}: its content does not match its name")
        if target.is_file() and hashlib.sha256(target.read_bytes()).hexdigest() == digest:
            continue
        partial = folder / f".{name}.{os.getpid()}.partial"
        partial.write_bytes(data)
        partial.replace(target)
    return folder


def run_case(raw: dict[str, Any], blobs: dict[str, bytes], settle: float) -> dict[str, Any]:
    """Worker side: write the FMUs (once per process), run one case, return its metrics."""
    import numpy as np

    from hsi_cosim.paper import analysis
    from hsi_cosim.scenario.loader import from_dict
    from hsi_cosim.studies.run import simulate

    folder = fmu_cache(blobs)
    out: dict[str, Any] = dict.fromkeys(METRICS)
    t0 = time.perf_counter()
    try:
        result = simulate(from_dict(raw, "sweep case", folder))
        s = result.summary
        err = np.abs(analysis.tracking_error(result.system, result.signals, result.values))
        out.update(final_tracking_error=float(err[-1].max()), peak_tracking_error=float(err.max()),
                   settled=bool(err[-1].max() < settle and not s["partial"]),
                   min_obstacle_clearance=min(o["min_distance"] - o["r_o"] for o in s["min_obstacle_distance"]),
                   min_inter_robot_distance=s["min_inter_robot_distance"], time_reached=s["time_reached"],
                   error=s["error"])
    except Exception as exc:  # noqa: BLE001 - a failing case is a result, not the end of the sweep
        out.update(settled=False, error=f"{type(exc).__name__}: {exc}")
    out["wall_time_s"] = time.perf_counter() - t0
    return out


def run_sweep(path: Path, out: Path, scheduler: str | None = None, workers: int | None = None,
              fmu_dir: str | None = None, progress: bool = True) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Run every case on Dask; write sweep.csv, sweep.json and (for a 2-D grid) sweep_heatmap.png."""
    import os

    from dask.distributed import Client, LocalCluster, as_completed
    from tqdm import tqdm

    spec, base, cases = load_cases(path)
    prepared, blobs = prepare(base, cases, fmu_dir)
    settle = float(spec.get("settle_tolerance", 0.05))
    workers = workers or os.cpu_count() or 1
    t0 = time.perf_counter()
    cluster = None if scheduler else LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                                   dashboard_address=":0")  # any free port
    with Client(scheduler or cluster) as client:
        blob_future = client.scatter(blobs, broadcast=True)
        futures = {client.submit(run_case, raw, blob_future, settle, pure=False): k for k, raw in enumerate(prepared)}
        results: list[dict[str, Any] | None] = [None] * len(cases)
        bar = tqdm(total=len(cases), unit="case", disable=not progress, leave=False)
        for future in as_completed(futures):
            k = futures[future]
            try:
                results[k] = future.result()
            except Exception as exc:  # noqa: BLE001 - e.g. a worker that died
                results[k] = dict.fromkeys(METRICS) | {"settled": False, "error": f"{type(exc).__name__}: {exc}"}
            bar.update(1)
        bar.close()
        n_workers = len(client.scheduler_info().get("workers", {}))
    if cluster is not None:
        cluster.close()
    wall = time.perf_counter() - t0
    rows = [dict(case, **res) for case, res in zip(cases, results)]
    meta = {"sweep": spec["name"], "cases": len(cases), "workers": n_workers, "wall_time_s": wall,
            "failed": sum(1 for r in rows if r["error"]), "settled": sum(1 for r in rows if r["settled"])}
    write(rows, list(dict.fromkeys(k for case in cases for k in case)), spec, meta, out)
    return rows, meta


def write(rows: list[dict[str, Any]], keys: list[str], spec: dict[str, Any], meta: dict[str, Any], out: Path) -> None:
    import csv

    out.mkdir(parents=True, exist_ok=True)
    with open(out / "sweep.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=[*keys, *METRICS], restval="")
        w.writeheader()
        w.writerows(rows)
    (out / "sweep.json").write_text(json.dumps(meta, indent=2) + "\n")
    if "grid" in spec and len(spec["grid"]) == 2:
        heatmap(rows, list(spec["grid"]), spec["grid"], out / "sweep_heatmap.png")


def heatmap(rows: list[dict[str, Any]], keys: list[str], grid: dict[str, list], path: Path) -> None:
    """Final tracking error over a 2-D grid (log colour scale); failed cases are marked x."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import LogNorm

    xs, ys = grid[keys[0]], grid[keys[1]]
    Z = np.full((len(ys), len(xs)), np.nan)
    for r in rows:
        if r["final_tracking_error"] is not None and not r["error"]:
            Z[ys.index(r[keys[1]]), xs.index(r[keys[0]])] = max(r["final_tracking_error"], 1e-12)
    fig, ax = plt.subplots(figsize=(6.5, 5))
    finite = Z[np.isfinite(Z)]
    norm = LogNorm(vmin=finite.min(), vmax=finite.max()) if finite.size and finite.min() < finite.max() else None
    im = ax.imshow(Z, origin="lower", cmap="viridis", norm=norm)
    for i in range(len(ys)):
        for j in range(len(xs)):
            text = "x" if not np.isfinite(Z[i, j]) else f"{Z[i, j]:.1e}"
            ax.text(j, i, text, ha="center", va="center", fontsize=7, color="w")
    ax.set_xticks(range(len(xs)), [str(x) for x in xs])
    ax.set_yticks(range(len(ys)), [str(y) for y in ys])
    ax.set_xlabel(keys[0])
    ax.set_ylabel(keys[1])
    fig.colorbar(im, ax=ax, label="final max |alpha X_l - X_r|")
    ax.set_title("Final tracking error (x: failed run)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
