"""What a scenario may ask of the machine, checked before anything is built or run: steps, memory."""
from __future__ import annotations

from typing import TYPE_CHECKING, Any

from hsi_cosim.errors import InputError

if TYPE_CHECKING:
    from hsi_cosim.engine.master import Experiment

MAX_STEPS = 10**8  # communication steps in one run: bounds the time and memory a scenario may ask for


def check_steps(source: str, n: float, h: float, t1: float) -> None:
    """Refuse a run of more than MAX_STEPS steps."""
    if n > MAX_STEPS:
        raise InputError(source, "experiment.step", f"{n:.3g} steps of {h:g} s to {t1:g} s; at most {MAX_STEPS:.0e} "
                         "(about 3 hours of CPU at 100 us a step): a longer step or a shorter run")


def check_memory(source: str, instances: dict[str, Any]) -> None:
    """Refuse, before anything is built, structures whose FMUs this machine cannot hold."""
    from fmu_build import FMU_TYPES, available_memory, estimated_memory

    need: dict[str, int] = {}
    for name, spec in instances.items():
        if spec["fmu"] in FMU_TYPES:
            try:
                need[name] = estimated_memory(spec["fmu"], spec.get("structure"))
            except ValueError as exc:
                raise InputError(source, f"instances.{name}.structure", str(exc)) from None
    have = available_memory()
    if sum(need.values()) > have:
        largest = max(need, key=need.get)
        raise InputError(source, f"instances.{largest}.structure",
                         f"the run needs about {sum(need.values()) / 1e9:.3g} GB (this instance "
                         f"{need[largest] / 1e9:.3g} GB); this machine has {have / 1e9:.3g} GB available")


RECORD_COPIES = 3  # the recorded values, the array the metrics and figures work on, and the CSV being written


def check_record_memory(source: str, experiment: Experiment, columns: int) -> None:
    """Refuse a run whose recorded results would not fit in this machine's memory."""
    from fmu_build import available_memory

    rows = int((experiment.stop_time - experiment.start_time) / experiment.interval) + 1
    need = RECORD_COPIES * 8 * rows * (columns + 1)
    have = available_memory()
    if need > have:
        raise InputError(source, "experiment.output_interval", f"{rows:.3g} points of {columns} signals take about "
                         f"{need / 1e9:.3g} GB to record; {have / 1e9:.3g} GB available (a longer interval, a "
                         "shorter run, fewer signals)")
