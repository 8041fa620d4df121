"""Cost of the device link's MAC: one TORQUE encoded and one STATE decoded per step, on the bridge's side.

    python benchmarks/bench_device.py [--repeat N]

Times, interleaved in blocks of calls (CPU time of this thread), the keyed BLAKE2b MAC of one datagram
alone (a step computes two: the TORQUE's and the STATE's), and one step's whole encode + decode.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from components import device

KEY = bytes(range(32))


def per_call(fn, calls: int) -> float:
    a = time.thread_time()
    for _ in range(calls):
        fn()
    return (time.thread_time() - a) / calls * 1e6


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=40)
    args = p.parse_args()
    state = device.encode(device.STATE, 7, 1.25, [0.1] * 6, KEY)

    def step() -> None:  # what the bridge does per step: a TORQUE out, a STATE in
        device.encode(device.TORQUE, 7, 1.0, [0.1, 0.2, 0.3, 0.005], KEY)
        device.decode(state, device.STATE, KEY)

    times = {"mac": [], "step": []}
    for _ in range(args.repeat):
        times["mac"].append(per_call(lambda: device._mac(KEY, state[:-16]), 2000))
        times["step"].append(per_call(step, 2000))
    med = {k: float(np.median(v)) for k, v in times.items()}
    print(f"keyed BLAKE2b MAC of one datagram: {med['mac']:.2f} us (CPU, median of {args.repeat} blocks)")
    print(f"one step's TORQUE encode + STATE decode, MACs included: {med['step']:.2f} us, of which the two MACs "
          f"{2 * med['mac']:.2f} us")


if __name__ == "__main__":
    main()
