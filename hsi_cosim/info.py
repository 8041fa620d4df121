"""Interface tables of FMUs (``hsi-cosim info``), generated from their modelDescription."""
from __future__ import annotations

from pathlib import Path

from fmpy.model_description import ModelDescription

from hsi_cosim.engine.fmu import archive_problem, interface
from hsi_cosim.engine.signals import split_element
from hsi_cosim.errors import InputError


def resolve(fmu: str, fmu_dir: str | None = None) -> str:
    """A .fmu path, or a built-in type name (built with its default structure)."""
    from fmu_build import FMU_TYPES, build_fmu

    if fmu in FMU_TYPES:
        return str(build_fmu(fmu, fmu_dir))
    if not Path(fmu).is_file():
        raise InputError(fmu, "", f"no such FMU file, and not a built-in type ({', '.join(FMU_TYPES)})")
    problem = archive_problem(fmu)
    if problem:
        raise InputError(fmu, "", problem)
    return fmu


def describe(fmu: str, fmu_dir: str | None = None, markdown: bool = False) -> str:
    """A table of an FMU's variables (vectors folded): causality, size, unit, feedthrough, description."""
    path = resolve(fmu, fmu_dir)
    fmu_interface = interface(path)
    md = fmu_interface.model_description
    by_name = {v.name: v for v in md.modelVariables}
    deps = fmu_interface.dependencies
    rows = []
    for base, elements in fmu_interface.vectors.items():
        v = by_name[elements[0]]
        size = "" if elements == [base] else str(len(elements))
        ft = ""
        if v.causality == "output":
            ins = sorted({split_element(d)[0] for e in elements for d in deps.get(e, [])})
            ft = ", ".join(ins) if ins else "none"
        start = "" if v.start is None or v.causality not in ("parameter", "input", "local") else str(v.start)
        desc = v.description or ""
        if size:  # element descriptions end in " (label)"
            desc = desc[: desc.rfind(" (")] if " (" in desc else desc
        rows.append((base, v.causality, v.type, size, v.unit or "", ft, start, desc))
    head = ("name", "causality", "type", "size", "unit", "feedthrough from", "start", "description")
    title = f"{md.modelName} ({Path(path).name}): {md.description or ''}"
    notes = derivatives(md)
    if markdown:
        lines = [f"**{title}**", *(["", notes] if notes else []), "", "| " + " | ".join(head) + " |",
                 "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(str(c).replace("|", "/") for c in r) + " |" for r in rows]
        return "\n".join(lines)
    widths = [max(len(str(r[i])) for r in [head, *rows]) for i in range(len(head) - 1)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths) + "  {}"
    return "\n".join([title, *([notes] if notes else []), fmt.format(*head)] + [fmt.format(*r) for r in rows])


def derivatives(md: ModelDescription) -> str:
    """What the FMU's co-simulation interface says about derivatives ('' for nothing)."""
    cs = md.coSimulation
    said = []
    if cs is not None and cs.canInterpolateInputs:
        said.append("takes its inputs' derivatives (canInterpolateInputs)")
    if cs is not None and cs.maxOutputDerivativeOrder:
        said.append(f"gives its outputs' up to order {cs.maxOutputDerivativeOrder} (maxOutputDerivativeOrder)")
    return f"Derivatives: {'; '.join(said)}." if said else ""
