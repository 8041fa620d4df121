"""Parameter sweeps on Dask: one co-simulation run per case, metrics collected into sweep.csv.

A sweep file names a base scenario, values set in every case ("set") and the
values to vary, as a grid (every combination) or a list of cases. Keys are
those of ``hsi_cosim.scenario.overrides`` ("instance.parameter",
"instance.structure.key" or "experiment.field"), applied as a command-line
option would be; a grid key "a.x+b.y" sets both to each of its values (one axis
for two channels, say). ``"storage": true`` computes the storage functional
(14)/(19) in every case: its largest value, the largest rise of W in one step
(W is non-increasing under the paper's assumptions) and the energy the human
supplied. A case is *bounded* when it reaches the stop time and
its tracking error never exceeds ``divergence_bound`` (default 100). The FMUs of every case are built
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
import math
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

CONNECT_TIMEOUT_S = 5  # seconds to reach a scheduler before the sweep is refused
MAX_CASES = 100_000  # cases in one sweep: bounds what a grid may ask for before anything is built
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
        "divergence_bound": {"type": "number", "exclusiveMinimum": 0},
        "storage": {"type": "boolean"},
    },
}
METRICS = ("bounded", "final_tracking_error", "peak_tracking_error", "settled", "min_obstacle_clearance",
           "min_inter_robot_distance", "max_storage", "max_W_rise", "supplied_energy", "wall_time_s",
           "time_reached", "error")
HEATMAPS = {  # metric -> (colour-bar label, log scale)
    "final_tracking_error": ("final max |alpha X_l - X_r|", True),
    "peak_tracking_error": ("largest max |alpha X_l - X_r|", True),
    "min_obstacle_clearance": ("smallest obstacle distance - r_o", False),
    "min_inter_robot_distance": ("smallest inter-robot distance", False),
    "max_storage": ("largest storage functional V (14)", True),
    "max_W_rise": ("largest rise of W (19) in one step", True),
    "bounded": ("bounded (1) or diverged (0)", False),
}


def overrides_of(case: dict[str, Any]) -> dict[str, Any]:
    """The overrides of a case: a key "a.x+b.y" sets each of its parts."""
    return {part: value for key, value in case.items() for part in key.split("+")}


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
        grid = spec["grid"]  # the schema has made each key's values a non-empty list
        if not grid:
            raise InputError(source, "grid", "expected at least one key with its values")
        count = math.prod(len(values) for values in grid.values())
        if count > MAX_CASES:
            raise InputError(source, "grid", f"{count} cases; at most {MAX_CASES}: a coarser grid, or several sweeps")
        keys = list(grid)
        cases = [dict(zip(keys, values)) for values in itertools.product(*grid.values())]
    else:
        cases = spec["cases"]
        if not cases:
            raise InputError(source, "cases", "expected at least one case")
        if len(cases) > MAX_CASES:
            raise InputError(source, "cases", f"{len(cases)} cases; at most {MAX_CASES}")
    apply_overrides(base, spec.get("set", {}), f"{source}: set")  # applied to every case
    for k, case in enumerate(cases):
        apply_overrides(copy.deepcopy(base), overrides_of(case), f"{source}: case {k}")
    return spec, {"raw": base, "dir": str(base_path.parent), "source": str(base_path)}, cases


def prepare(base: dict[str, Any], cases: list[dict[str, Any]], fmu_dir: str | None) -> tuple[list[dict], dict]:
    """Validate every case here (building its FMUs); return the case scenarios with FMU file names, and the FMUs."""
    from hsi_cosim.paper.system import check_start
    from hsi_cosim.scenario.loader import check_initialization, from_dict

    blobs: dict[str, bytes] = {}
    prepared = []
    for case in cases:
        raw = apply_overrides(copy.deepcopy(base["raw"]), overrides_of(case), base["source"])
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


def run_case(raw: dict[str, Any], blobs: dict[str, bytes], settle: float, bound: float = 100.0,
             storage: bool = False) -> dict[str, Any]:
    """Worker side: write the FMUs (once per process), run one case, return its metrics."""
    import numpy as np

    from hsi_cosim.scenario.loader import from_dict
    from hsi_cosim.studies.run import simulate

    folder = fmu_cache(blobs)
    out: dict[str, Any] = dict.fromkeys(METRICS)
    t0 = time.perf_counter()
    try:
        result = simulate(from_dict(raw, "sweep case", folder), storage=storage)
        s = result.summary
        err = np.abs(result.trajectory.error)
        peak = float(err.max())
        out.update(bounded=bool(not s["partial"] and np.isfinite(peak) and peak <= bound),
                   final_tracking_error=float(err[-1].max()), peak_tracking_error=peak,
                   settled=bool(err[-1].max() < settle and not s["partial"]),
                   min_obstacle_clearance=min(o["min_distance"] - o["r_o"] for o in s["min_obstacle_distance"]),
                   min_inter_robot_distance=s["min_inter_robot_distance"], time_reached=s["time_reached"],
                   error=s["error"])
        if "storage" in s:
            st = s["storage"]
            out.update(max_storage=st["V_max"], max_W_rise=st["max_rise_W"], supplied_energy=st["E_final"])
    except Exception as exc:  # a failing case is a result, not the end of the sweep
        out.update(bounded=False, settled=False, error=f"{type(exc).__name__}: {exc}")
    out["wall_time_s"] = time.perf_counter() - t0
    return out


def security(scheduler: str | None, tls: dict[str, str | None] | None = None) -> Any:
    """Dask's Security for a scheduler address: for tls://, the CA, certificate and key given (``tls``:
    ca_file, cert, key), else those of Dask's configuration (distributed.comm.tls); None for another scheme.

    Raises ValueError naming what is missing, or a file that cannot be read.
    """
    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.comm.registry import get_backend
    from distributed.security import Security

    if scheduler is not None:
        try:
            scheme, location = parse_address(scheduler, strict=True)
            get_backend(scheme)
            parse_host_port(location)
        except (ValueError, TypeError) as exc:
            raise ValueError(f"expected a Dask scheduler address scheme://host:port (tcp or tls), got {scheduler!r}: "
                             f"{str(exc).splitlines()[0][:80]}") from None
    given = {k: v for k, v in (tls or {}).items() if v}
    if not scheduler or not scheduler.startswith("tls://"):
        if given:
            raise ValueError("--tls-* options need a tls:// scheduler address")
        return None
    for name, file in given.items():
        if not Path(file).is_file():
            raise ValueError(f"--tls-{name.replace('_', '-')} {file}: no such file")
    sec = Security(tls_ca_file=given.get("ca_file"), tls_client_cert=given.get("cert"),
                   tls_client_key=given.get("key"), require_encryption=True)
    missing = [f"--tls-{o}" for o, v in (("ca-file", sec.tls_ca_file), ("cert", sec.tls_client_cert)) if not v]
    if missing:
        raise ValueError(f"a tls:// scheduler needs {' and '.join(missing)} (and --tls-key unless the certificate "
                         "file holds the key), or Dask's distributed.comm.tls configuration")
    return sec


def run_sweep(path: Path, out: Path, scheduler: str | None = None, workers: int | None = None,
              fmu_dir: str | None = None, progress: bool = True,
              tls: dict[str, str | None] | None = None) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Run every case on Dask; write sweep.csv, sweep.json and (for a 2-D grid) sweep_heatmap.png.

    ``scheduler``: an existing scheduler's address (tls:// with ``tls``, see :func:`security`); else a local
    cluster of ``workers`` processes, listening on loopback only and without a dashboard.
    """
    import os

    from dask.distributed import Client, LocalCluster, as_completed
    from tqdm import tqdm

    spec, base, cases = load_cases(path)
    prepared, blobs = prepare(base, cases, fmu_dir)
    settle = float(spec.get("settle_tolerance", 0.05))
    bound, storage = float(spec.get("divergence_bound", 100.0)), bool(spec.get("storage", False))
    workers = workers or os.cpu_count() or 1
    t0 = time.perf_counter()
    sec = security(scheduler, tls)
    cluster = None if scheduler else LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                                   host="127.0.0.1", dashboard_address=None)
    try:
        client = Client(scheduler or cluster, security=sec, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError) as exc:
        raise InputError("--scheduler", str(scheduler), f"no Dask scheduler answered within {CONNECT_TIMEOUT_S} s "
                         f"({type(exc).__name__})") from None
    with client:
        blob_future = client.scatter(blobs, broadcast=True)
        futures = {client.submit(run_case, raw, blob_future, settle, bound, storage, pure=False): k
                   for k, raw in enumerate(prepared)}
        results: list[dict[str, Any] | None] = [None] * len(cases)
        bar = tqdm(total=len(cases), unit="case", disable=not progress, leave=False)
        for future in as_completed(futures):
            k = futures[future]
            try:
                results[k] = future.result()
            except Exception as exc:  # e.g. a worker that died
                results[k] = dict.fromkeys(METRICS) | {"bounded": False, "settled": False,
                                                       "error": f"{type(exc).__name__}: {exc}"}
            bar.update(1)
        bar.close()
        info = client.scheduler_info()
        n_workers, address = len(info.get("workers", {})), info.get("address")
    if cluster is not None:
        cluster.close()
    wall = time.perf_counter() - t0
    rows = [dict(case, **res) for case, res in zip(cases, results)]
    meta = {"sweep": spec["name"], "cases": len(cases), "workers": n_workers, "scheduler": address, "wall_time_s": wall,
            "failed": sum(1 for r in rows if r["error"]), "settled": sum(1 for r in rows if r["settled"]),
            "bounded": sum(1 for r in rows if r["bounded"])}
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
    if "grid" in spec and len(spec["grid"]) in (2, 3):
        for metric in HEATMAPS:
            if any(r.get(metric) is not None for r in rows):
                heatmap(rows, spec["grid"], metric, out / f"heatmap_{metric}.png")


def heatmap(rows: list[dict[str, Any]], grid: dict[str, list], metric: str, path: Path) -> None:
    """One metric over a 2-D grid (one panel per value of a third key); failed runs are marked x."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import LogNorm, Normalize

    keys = list(grid)
    xs, ys = grid[keys[0]], grid[keys[1]]
    panels = grid[keys[2]] if len(keys) == 3 else [None]
    Z = np.full((len(panels), len(ys), len(xs)), np.nan)
    for r in rows:
        value = r.get(metric)
        if value is not None and (not r["error"] or metric == "bounded"):
            k = panels.index(r[keys[2]]) if len(keys) == 3 else 0
            Z[k, ys.index(r[keys[1]]), xs.index(r[keys[0]])] = float(value)
    label, log = HEATMAPS[metric]
    finite = Z[np.isfinite(Z)]
    if log:
        finite = finite[finite > 0]
        Z = np.where(Z > 0, Z, np.nan)
    lo, hi = (finite.min(), finite.max()) if finite.size else (0.0, 1.0)
    norm = (LogNorm if log and lo < hi else Normalize)(vmin=lo, vmax=hi if hi > lo else lo + 1)
    fig, axes = plt.subplots(1, len(panels), figsize=(1.2 + 4.2 * len(panels), 4.2), squeeze=False)
    for k, ax in enumerate(axes[0]):
        im = ax.imshow(Z[k], origin="lower", cmap="viridis", norm=norm, aspect="auto")
        for i in range(len(ys)):
            for j in range(len(xs)):
                v = Z[k, i, j]
                ax.text(j, i, "x" if not np.isfinite(v) else f"{v:.2g}", ha="center", va="center", fontsize=7,
                        color="w")
        ax.set_xticks(range(len(xs)), [str(x) for x in xs])
        ax.set_yticks(range(len(ys)), [str(y) for y in ys])
        ax.set_xlabel(keys[0])
        if k == 0:
            ax.set_ylabel(keys[1])
        if panels[k] is not None:
            ax.set_title(f"{keys[2]} = {panels[k]}", fontsize=9)
    fig.colorbar(im, ax=axes[0].tolist(), label=label)
    fig.suptitle(f"{metric} (x: failed run)", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
