"""System Structure and Parameterization (SSP 1.0) and OSP system-structure export, and SSP import.

``export(scenario, target, "ssp")`` writes an SSP archive: SystemStructure.ssd
(the components with their connected connectors, inline ssd:ParameterValues,
every scalar connection, the default experiment with libcosim's fixed-step
annotation) and the FMUs under resources/. The master's own settings that SSP
has no element for (algorithm, output interval, recorded signals, analysis
roles) travel in an annotation of type "org.hsi-cosim", so nothing is dropped.
``export(..., "osp")`` writes a folder with OspSystemStructure.xml (libcosim's
native format) and the FMUs; OSP's fixedStep algorithm is Jacobi, so a
Gauss-Seidel scenario is refused.

``load(path)`` turns an SSP archive (or a folder holding SystemStructure.ssd)
into a scenario dict that ``scenario.from_dict`` validates like any other,
reading inline parameter values or .ssv files.
"""
from __future__ import annotations

import atexit
import json
import shutil
import tempfile
import zipfile
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

from hsi_cosim.errors import InputError
from hsi_cosim.fmu import variables
from hsi_cosim.scenario import Scenario

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "https://opensimulationplatform.com/SSP/OSPAnnotations",
    "hsi": "urn:hsi-cosim:ssp",
}
OSP_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
ANNOTATION = "org.hsi-cosim"
for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)


def _q(tag: str) -> str:
    prefix, name = tag.split(":")
    return f"{{{NS[prefix]}}}{name}"


def _literal(value: float | str, vtype: str) -> str:
    return value if vtype == "String" else f"{float(value):.17g}"


def _settings(sc: Scenario) -> dict[str, Any]:
    exp = sc.experiment
    return {"algorithm": exp.algorithm, "step": exp.step, "output_interval": sc.output_interval,
            "record": [f"{i}.{v}" for i, v in sc.record], "analysis": sc.analysis,
            "description": sc.description}


def export(sc: Scenario, target: Path, fmt: str = "ssp") -> Path:
    """Write the scenario as an SSP archive (fmt "ssp") or an OSP folder (fmt "osp")."""
    if fmt == "osp" and sc.experiment.algorithm != "jacobi":
        raise InputError(sc.source, "experiment.algorithm", "OSP's fixedStep algorithm is Jacobi; export a "
                         "Gauss-Seidel scenario with --algorithm jacobi, or as SSP (which keeps the algorithm)")
    target = Path(target)
    with tempfile.TemporaryDirectory(prefix="hsi_ssp_") as tmp:
        root = Path(tmp) / "system"
        (root / "resources").mkdir(parents=True)
        sources = {}
        for setup in sc.instances:
            name = Path(setup.path).name
            shutil.copy2(setup.path, root / "resources" / name)
            sources[setup.name] = f"resources/{name}"
        if fmt == "ssp":
            _write_ssd(sc, sources, root / "SystemStructure.ssd")
            partial = target.with_name(f".{target.name}.partial")
            with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as zf:
                for f in sorted(root.rglob("*")):
                    if f.is_file():
                        zf.write(f, f.relative_to(root).as_posix())
            partial.replace(target)
        elif fmt == "osp":
            _write_osp(sc, sources, root / "OspSystemStructure.xml")
            (root / "hsi_cosim_settings.json").write_text(json.dumps(_settings(sc), indent=2) + "\n")
            if target.exists():
                shutil.rmtree(target)
            shutil.copytree(root, target)
        else:
            raise InputError(sc.source, "", f"unknown export format {fmt!r}: expected ssp or osp")
    return target


def _write_ssd(sc: Scenario, sources: dict[str, str], path: Path) -> None:
    exp = sc.experiment
    root = ET.Element(_q("ssd:SystemStructureDescription"), version="1.0", name=sc.name)
    system = ET.SubElement(root, _q("ssd:System"), name=sc.name)
    if sc.description:
        system.set("description", sc.description)
    elements = ET.SubElement(system, _q("ssd:Elements"))
    for setup in sc.instances:
        vars_ = variables(setup.path)
        comp = ET.SubElement(elements, _q("ssd:Component"), name=setup.name, source=sources[setup.name],
                             type="application/x-fmu-sharedlibrary")
        used = [c.src_var for c in sc.connections if c.src == setup.name] + \
               [c.dst_var for c in sc.connections if c.dst == setup.name]
        connectors = ET.SubElement(comp, _q("ssd:Connectors"))
        for name in dict.fromkeys(used):
            conn = ET.SubElement(connectors, _q("ssd:Connector"), name=name, kind=vars_[name].causality)
            ET.SubElement(conn, _q("ssc:Real"))
        if setup.start_values:
            binding = ET.SubElement(ET.SubElement(comp, _q("ssd:ParameterBindings")), _q("ssd:ParameterBinding"))
            values = ET.SubElement(binding, _q("ssd:ParameterValues"))
            pset = ET.SubElement(values, _q("ssv:ParameterSet"), version="1.0", name=f"{setup.name}_parameters")
            params = ET.SubElement(pset, _q("ssv:Parameters"))
            for name, value in setup.start_values.items():
                vtype = vars_[name].type
                p = ET.SubElement(params, _q("ssv:Parameter"), name=name)
                ET.SubElement(p, _q(f"ssv:{vtype}"), value=_literal(value, vtype))
    connections = ET.SubElement(system, _q("ssd:Connections"))
    for c in sc.connections:
        ET.SubElement(connections, _q("ssd:Connection"), startElement=c.src, startConnector=c.src_var,
                      endElement=c.dst, endConnector=c.dst_var)
    default = ET.SubElement(root, _q("ssd:DefaultExperiment"), startTime=repr(exp.start_time),
                            stopTime=repr(exp.stop_time))
    annotations = ET.SubElement(default, _q("ssd:Annotations"))
    osp = ET.SubElement(annotations, _q("ssc:Annotation"), type="com.opensimulationplatform")
    ET.SubElement(ET.SubElement(osp, _q("osp:Algorithm")), _q("osp:FixedStepAlgorithm"), baseStepSize=repr(exp.step))
    ours = ET.SubElement(annotations, _q("ssc:Annotation"), type=ANNOTATION)
    ET.SubElement(ours, _q("hsi:Settings")).text = json.dumps(_settings(sc))
    ET.ElementTree(root).write(path, encoding="UTF-8", xml_declaration=True)


def _write_osp(sc: Scenario, sources: dict[str, str], path: Path) -> None:
    exp = sc.experiment
    root = ET.Element(f"{{{OSP_NS}}}OspSystemStructure", version="0.1")
    ET.SubElement(root, f"{{{OSP_NS}}}StartTime").text = repr(exp.start_time)
    ET.SubElement(root, f"{{{OSP_NS}}}BaseStepSize").text = repr(exp.step)
    ET.SubElement(root, f"{{{OSP_NS}}}Algorithm").text = "fixedStep"
    sims = ET.SubElement(root, f"{{{OSP_NS}}}Simulators")
    for setup in sc.instances:
        vars_ = variables(setup.path)
        sim = ET.SubElement(sims, f"{{{OSP_NS}}}Simulator", name=setup.name, source=sources[setup.name])
        if setup.start_values:
            init = ET.SubElement(sim, f"{{{OSP_NS}}}InitialValues")
            for name, value in setup.start_values.items():
                vtype = vars_[name].type
                iv = ET.SubElement(init, f"{{{OSP_NS}}}InitialValue", variable=name)
                ET.SubElement(iv, f"{{{OSP_NS}}}{vtype}", value=_literal(value, vtype))
    conns = ET.SubElement(root, f"{{{OSP_NS}}}Connections")
    for c in sc.connections:
        vc = ET.SubElement(conns, f"{{{OSP_NS}}}VariableConnection")
        ET.SubElement(vc, f"{{{OSP_NS}}}Variable", simulator=c.src, name=c.src_var)
        ET.SubElement(vc, f"{{{OSP_NS}}}Variable", simulator=c.dst, name=c.dst_var)
    ET.register_namespace("", OSP_NS)
    ET.ElementTree(root).write(path, encoding="UTF-8", xml_declaration=True)


def _unpack(path: Path) -> Path:
    """The folder holding SystemStructure.ssd: the path itself, or an extracted archive (removed at exit)."""
    if path.is_dir():
        return path
    folder = Path(tempfile.mkdtemp(prefix="hsi_ssp_"))
    atexit.register(shutil.rmtree, folder, True)
    try:
        with zipfile.ZipFile(path) as zf:
            zf.extractall(folder)
    except (OSError, zipfile.BadZipFile) as exc:
        raise InputError(str(path), "", f"not an SSP archive: {exc}") from None
    return folder


def load(path: Path | str) -> tuple[dict[str, Any], Path]:
    """A scenario dict (and its base folder) from an SSP archive or folder; raises InputError."""
    path = Path(path)
    source = str(path)
    if not path.exists():
        raise InputError(source, "", "no such file")
    folder = _unpack(path)
    ssd = folder / "SystemStructure.ssd"
    try:
        root = ET.parse(ssd).getroot()
    except (OSError, ET.ParseError) as exc:
        raise InputError(source, "SystemStructure.ssd", f"cannot read: {exc}") from None
    system = root.find("ssd:System", NS)
    if system is None:
        raise InputError(source, "SystemStructure.ssd", "no ssd:System element")
    instances: dict[str, Any] = {}
    for comp in system.findall("ssd:Elements/ssd:Component", NS):
        name, src = comp.get("name"), comp.get("source")
        params: dict[str, Any] = {}
        for binding in comp.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            if binding.get("source"):
                pset = ET.parse(folder / binding.get("source")).getroot()
            else:
                pset = binding.find("ssd:ParameterValues/ssv:ParameterSet", NS)
            for p in pset.findall("ssv:Parameters/ssv:Parameter", NS) if pset is not None else []:
                prefix = binding.get("prefix") or ""
                value_node = next(iter(p), None)
                if value_node is None:
                    continue
                kind = value_node.tag.split("}")[1]
                raw = value_node.get("value")
                params[p.get("name")[len(prefix):]] = raw if kind == "String" else float(raw)
        instances[name] = {"fmu": str((folder / src).resolve()), "parameters": params}
    connections = [[f"{c.get('startElement')}.{c.get('startConnector')}",
                    f"{c.get('endElement')}.{c.get('endConnector')}"]
                   for c in system.findall("ssd:Connections/ssd:Connection", NS)]
    experiment: dict[str, Any] = {}
    settings: dict[str, Any] = {}
    default = root.find("ssd:DefaultExperiment", NS)
    if default is not None:
        experiment["start_time"] = float(default.get("startTime", 0.0))
        if default.get("stopTime") is not None:
            experiment["stop_time"] = float(default.get("stopTime"))
        for ann in default.findall("ssd:Annotations/ssc:Annotation", NS):
            fixed = ann.find("osp:Algorithm/osp:FixedStepAlgorithm", NS)
            if ann.get("type") == "com.opensimulationplatform" and fixed is not None:
                experiment["step"] = float(fixed.get("baseStepSize"))
            node = ann.find("hsi:Settings", NS)
            if ann.get("type") == ANNOTATION and node is not None and node.text:
                settings = json.loads(node.text)
    if "algorithm" in settings:
        experiment["algorithm"] = settings["algorithm"]
    if "output_interval" in settings:
        experiment["output_interval"] = settings["output_interval"]
    if "step" not in experiment and "step" in settings:
        experiment["step"] = settings["step"]
    scenario = {"name": root.get("name") or path.stem, "instances": instances, "connections": connections,
                "experiment": experiment}
    for key in ("record", "analysis", "description"):
        if settings.get(key):
            scenario[key] = settings[key]
    return scenario, folder
