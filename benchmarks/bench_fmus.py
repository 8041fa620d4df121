"""Cost of one doStep and one batched getReal/setReal of each FMU's interface, through FMPy, and of the native loader.

    python benchmarks/bench_fmus.py [--repeat N] [--step H]

Each FMU is driven alone through hsi_cosim.engine.fmu.FmuInstance (the master's own
calls): inputs are set to fixed plausible values, then setReal(all inputs),
getReal(all outputs) and doStep are timed separately, averaged over N repeats.

The loader (fmu_build.native, the FMU's binary): one getReal of a DelayLine's outputs
through it (served by its direct access) against the same call straight into
pythonfmu's library, and one getInteger (which its trampoline forwards) both ways,
on the same instance, timed in alternating blocks of calls (CPU time of this thread); and a getReal through
the loader cycling over K distinct lists (the six outputs in K orders), K = 1 ... 512: the cost of a list
the loader has planned before, whatever their number.
"""
from __future__ import annotations

import argparse
import ctypes
import os
import sys
import tempfile
import time
from itertools import islice, permutations

import numpy as np

from fmu_build import build_fmu, native
from hsi_cosim.engine.fmu import interface, open_instance
from hsi_cosim.engine.fmu_base import raw_function

SWARM_Q = [40.0, 14.0, 48.0, 14.0, 56.0, 14.0, 64.0, 14.0, 40.0, 24.0, 48.0, 24.0, 56.0, 24.0, 64.0, 24.0]
INPUTS = {  # plausible input values per FMU type
    "HumanOperator": {"X_l": [1.0, 2.0, 3.0], "dX_l": [0.1, 0.0, -0.1]},
    "MasterArm": {"u_l": [0.1, -0.2, 0.3], "F_l": [1.0, 0.0, 0.5]},
    "MasterController": {"q_l": [-0.2, 0.1, 0.2], "dq_l": [0.01, 0.02, -0.01],
                         "X_r_delayed": [52.0, 19.0, 52.5], "dX_r_delayed": [0.1, 0.0, 0.2]},
    "DelayLine": {"u": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]},
    "NetworkChannel": {"u": [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]},
    "SwarmController": {"q_r": SWARM_Q, "dq_r": [0.1] * 16, "X_l_delayed": [5.0, 2.0, 4.0],
                        "dX_l_delayed": [0.0, 0.1, 0.0]},
    "SwarmPlant": {"u_r": [0.5] * 16, "u_e": [0.0] * 16},
}


def bench(fmu_type: str, fmu_dir: str, repeat: int, h: float) -> dict[str, float]:
    path = str(build_fmu(fmu_type, fmu_dir))
    inst = open_instance(fmu_type, path)
    names = interface(path).variables
    ins = [f"{b}[{i + 1}]" for b, vals in INPUTS[fmu_type].items() for i in range(len(vals))]
    values = np.array([v for vals in INPUTS[fmu_type].values() for v in vals])
    outs = [n for n, v in names.items() if v.causality == "output"]
    inst.bind(ins, outs)
    inst.instantiate(0.0, None)
    inst.enter_initialization()
    inst.set_inputs(values)
    inst.get_outputs()
    inst.exit_initialization()
    t_set = t_get = t_step = 0.0
    t = 0.0
    for _ in range(repeat):
        a = time.perf_counter()
        inst.set_inputs(values)
        b = time.perf_counter()
        inst.get_outputs()
        c = time.perf_counter()
        inst.do_step(t, h)
        d = time.perf_counter()
        t += h
        t_set += b - a
        t_get += c - b
        t_step += d - c
    inst.close()
    scale = 1e6 / repeat
    return {"inputs": len(ins), "outputs": len(outs), "setReal_us": t_set * scale, "getReal_us": t_get * scale,
            "doStep_us": t_step * scale}


LIST_COUNTS = (1, 8, 9, 64, 512)


def bench_loader(fmu_dir: str, blocks: int = 60, calls: int = 2000) -> dict[str, float]:
    """Per-call CPU time (microseconds) of a DelayLine's getReal of its outputs through the loader (direct access)
    and straight into pythonfmu's library, and of its getInteger (forwarded by a trampoline) both ways."""
    path = str(build_fmu("DelayLine", fmu_dir))
    inst = open_instance("loader", path)
    inst.bind([], [n for n, v in interface(path).variables.items() if v.causality == "output"])
    inst.instantiate(0.0, None)
    inst.enter_initialization()
    inst.exit_initialization()
    inst.get_outputs()  # computed once: the getReal below is the transfer alone
    folder = os.path.join(inst.slave.unzipDirectory, "binaries", "linux64")
    library = ctypes.CDLL(os.path.join(folder, f"DelayLine{native.PYTHONFMU_SUFFIX}"))  # the same library
    pythonfmus = ctypes.c_void_p(ctypes.c_void_p.from_address(inst._component.value).value)  # the record's first field
    buf = inst._out
    width = (ctypes.c_uint * 1)(inst.vars["width"].valueReference)
    value = (ctypes.c_int * 1)()
    one = ctypes.c_size_t(1)
    get_int = raw_function(inst.slave.dll, "fmi2GetInteger")
    prepared = {  # (function, arguments): prototypes and arguments made once, outside the timed loops
        "getReal loader": (inst._get_real, (inst._component, buf.value_references, buf.c_size, buf.values)),
        "getReal pythonfmu": (raw_function(library, "fmi2GetReal"),
                              (pythonfmus, buf.value_references, buf.c_size, buf.values)),
        "getInteger loader": (get_int, (inst._component, width, one, value)),
        "getInteger pythonfmu": (raw_function(library, "fmi2GetInteger"), (pythonfmus, width, one, value)),
    }
    times: dict[str, list[float]] = {name: [] for name in prepared}
    for block in range(blocks):
        for name, (fn, args) in list(prepared.items())[:: 1 if block % 2 else -1]:
            a = time.thread_time()
            for _ in range(calls):
                fn(*args)
            times[name].append((time.thread_time() - a) / calls * 1e6)
    refs = list(buf.value_references)
    for k in LIST_COUNTS:  # each list planned once before the timing; then k lists in turn
        lists = [(ctypes.c_uint * 6)(*(refs[i] for i in order)) for order in islice(permutations(range(6)), k)]
        calls_per_list = max(1, calls // k)
        for vr in lists:
            inst._get_real(inst._component, vr, buf.c_size, buf.values)
        spent = []
        for _ in range(blocks // 4):
            a = time.thread_time()
            for _ in range(calls_per_list):
                for vr in lists:
                    inst._get_real(inst._component, vr, buf.c_size, buf.values)
            spent.append((time.thread_time() - a) / (calls_per_list * k) * 1e6)
        times[f"lists {k}"] = spent
    inst.close()
    median = {name: float(np.median(t)) for name, t in times.items()}
    diff = np.array(times["getInteger loader"]) - np.array(times["getInteger pythonfmu"])
    return median | {"trampoline_us": median["getInteger loader"] - median["getInteger pythonfmu"],
                     "spread_us": float(np.std(diff) / np.sqrt(blocks))}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=2000)
    p.add_argument("--step", type=float, default=0.001)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as d:
        print(f"per call, microseconds, communication step {args.step:g} s, {args.repeat} repeats")
        print(f"{'FMU':<18}{'in':>4}{'out':>5}{'setReal':>10}{'getReal':>10}{'doStep':>10}")
        total = 0.0
        for fmu_type in INPUTS:
            r = bench(fmu_type, d, args.repeat, args.step)
            if fmu_type != "NetworkChannel":  # the paper's six blocks; the channel takes a DelayLine's place
                total += r["setReal_us"] + r["getReal_us"] + r["doStep_us"]
            print(f"{fmu_type:<18}{r['inputs']:>4}{r['outputs']:>5}{r['setReal_us']:>10.1f}{r['getReal_us']:>10.1f}"
                  f"{r['doStep_us']:>10.1f}")
        print(f"sum of one set+get+step over the six blocks of Fig. 2: {total:.1f} us")
        if native.loader_binary(2) is None:
            print("native loader: not built here (no C compiler)")
        else:
            r = bench_loader(d)
            print(f"DelayLine getReal of its 6 outputs, CPU per call: {r['getReal loader']:.3f} us through the "
                  f"loader (direct access), {r['getReal pythonfmu']:.3f} us straight into pythonfmu's library")
            print(f"DelayLine getInteger (forwarded): {r['getInteger loader']:.3f} us through the loader, "
                  f"{r['getInteger pythonfmu']:.3f} us straight: the trampoline adds {r['trampoline_us']:+.3f} us "
                  f"(standard error {r['spread_us']:.3f} us)")
            print("DelayLine getReal through the loader, CPU per call, cycling over K lists: " +
                  ", ".join(f"K = {k}: {r[f'lists {k}']:.3f} us" for k in LIST_COUNTS))


if __name__ == "__main__":
    main()
    sys.stdout.flush()
    os._exit(0)  # as hsi-cosim: pythonfmu's exit-time finalizer can abort a normal exit (docs/fmus.md)
