"""Makers of bad input for the table-driven tests (each writes its input into a fresh folder), and their check:
exit 2, one line naming the file or option and what was expected, nothing written, nothing left in TMPDIR."""
import json
import os
import re
import tempfile
import zipfile
from pathlib import Path

from helpers import PAPER, SCENARIOS
from hsi_cosim.cli import main

PAPER_RAW = json.loads(PAPER.read_text())


def paper(change=None) -> str:
    raw = json.loads(json.dumps(PAPER_RAW))
    if change:
        change(raw)
    return json.dumps(raw)


def write(name: str, content: str | bytes):
    def make(d: Path) -> Path:
        path = d / name
        path.write_bytes(content if isinstance(content, bytes) else content.encode())
        return path
    return make


def ssp_with(ssd_change=None, extra: dict[str, str] | None = None):
    """An SSP folder of the paper system exported by hsi-cosim, with its .ssd text changed."""
    def make(d: Path) -> Path:
        from hsi_cosim import scenario
        from hsi_cosim.scenario import ssp_write

        archive = ssp_write.export(scenario.load(PAPER, None, d.parent / "fmus"), d / "p.ssp")
        folder = d / "system"
        with zipfile.ZipFile(archive) as zf:
            zf.extractall(folder)
        archive.unlink()
        ssd = folder / "SystemStructure.ssd"
        if ssd_change:
            ssd.write_text(ssd_change(ssd.read_text()))
        for name, text in (extra or {}).items():
            (folder / name).write_text(text)
        return folder
    return make


def fmu_with_absolute_member(d: Path) -> Path:
    from fmu_build import build_fmu

    good = build_fmu("DelayLine", d.parent / "fmus")
    bad = d / "evil.fmu"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bad, "w") as dst:
        for item in src.infolist():
            dst.writestr(item, src.read(item))
        dst.writestr("/tmp/hsi-cosim-evil.txt", "x")
    (d / "s.json").write_text(paper(lambda r: r["instances"].__setitem__("delay_l2r", {"fmu": "evil.fmu"})))
    return d / "s.json"


def fmu_with_bomb(d: Path) -> Path:
    """A DelayLine FMU with a 20 MB member of zeros (it deflates to about 20 kB)."""
    from fmu_build import build_fmu

    good = build_fmu("DelayLine", d.parent / "fmus")
    bad = d / "bomb.fmu"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(bad, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            dst.writestr(item, src.read(item))
        dst.writestr("resources/zeros.bin", bytes(20 << 20))
    (d / "s.json").write_text(paper(lambda r: r["instances"].__setitem__("delay_l2r", {"fmu": "bomb.fmu"})))
    return d / "s.json"


def ssp_archive_with_bomb(d: Path) -> Path:
    folder = ssp_with()(d)
    archive = d / "bomb.ssp"
    with zipfile.ZipFile(archive, "w", zipfile.ZIP_DEFLATED) as zf:
        for path in folder.rglob("*"):
            zf.write(path, path.relative_to(folder).as_posix())
        zf.writestr("resources/zeros.bin", bytes(20 << 20))
    return archive


def deep(d: Path) -> Path:
    path = d / "deep.json"
    path.write_text("[" * 100_000 + "]" * 100_000)
    return path


def folder(d: Path) -> Path:
    (d / "a_folder").mkdir()
    return d / "a_folder"


def set_param(inst, name, value):
    return lambda raw: raw["instances"][inst]["parameters"].__setitem__(name, value)


def set_params(*changes):
    """Several set_param changes, (instance, name, value) each, applied in order."""
    return lambda raw: [set_param(*c)(raw) for c in changes]


def set_q_r(pairs):
    def change(raw):
        q = raw["instances"]["swarm"]["parameters"]["q_r_0"]
        for i, xy in pairs.items():
            q[2 * i:2 * i + 2] = xy
    return change


def network(**parameters) -> str:
    """paper.json with a NetworkChannel of the given parameters for delay_l2r."""
    def change(raw):
        raw["instances"]["delay_l2r"]["fmu"] = "NetworkChannel"
        raw["instances"]["delay_l2r"]["parameters"].update(parameters)
    return paper(change)


def fifo(name: str, where: str = "."):
    """The paper scenario, and a FIFO at ``where/name`` (a target no output may be written over)."""
    def make(d: Path) -> Path:
        (d / where).mkdir(exist_ok=True)
        os.mkfifo(d / where / name)
        (d / "s.json").write_text(paper())
        return d / "s.json"
    return make


def controllers(name: str, change) -> str:
    """A configuration of the controller comparison (scenarios/controllers_NAME.json), changed."""
    raw = json.loads((SCENARIOS / f"controllers_{name}.json").read_text())
    change(raw)
    return json.dumps(raw)


def drop_connection(target: str):
    return lambda raw: raw.__setitem__("connections", [c for c in raw["connections"] if c[1] != target])


def sweep_of(**spec):
    def make(d: Path) -> Path:
        (d / "sweep.json").write_text(json.dumps({"name": "s", "base": str(PAPER), **spec}))
        return d / "sweep.json"
    return make


def ros_swarm(**parameters) -> str:
    """scenarios/ros_swarm.json with the RosSwarm instance's parameters changed."""
    raw = json.loads((SCENARIOS / "ros_swarm.json").read_text())
    raw["instances"]["swarm"]["parameters"].update(parameters)
    return json.dumps(raw)


def ros_device(**parameters) -> str:
    """scenarios/ros_device.json with the RosDevice instance's parameters changed."""
    raw = json.loads((SCENARIOS / "ros_device.json").read_text())
    raw["instances"]["master_arm"]["parameters"].update(parameters)
    return json.dumps(raw)


def bridge_port(port: int) -> dict:
    raw = json.loads((SCENARIOS / "device_emulator.json").read_text())
    raw["instances"]["master_arm"]["parameters"]["device_port"] = port
    return raw



def answered_in_one_line(tmp_path, fmu_dir, capsys, monkeypatch, make, argv, message) -> None:
    """Run the command ``argv`` ({file}: what ``make`` wrote, {out}: an output folder, {dir}: the case's folder)
    in-process on the case's input; it must exit 2 with one line holding ``message`` and write nothing."""
    work = tmp_path / "case"
    work.mkdir()
    (tmp_path / "fmus").symlink_to(fmu_dir)  # the cases that build FMUs reuse the session's
    temp = tmp_path / "tmp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    monkeypatch.chdir(work)
    path = make(work)
    capsys.readouterr()
    out = work / "out"
    args = [a.format(file=path, out=out, dir=work) for a in argv]
    if args[0] != "--fmu-dir":
        args = ["--fmu-dir", str(fmu_dir), *args]
    code = main(args)
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("hsi-cosim: error: ") and "Traceback" not in err, err
    assert message in err, err
    shown = re.sub(re.escape(str(tmp_path.parent)) + r"\S*", "<tmp>", err)  # the test's own folders, elided or not
    assert len(shown) < 200, err  # one readable line
    assert not out.exists() and not (work / "results").exists()
    from hsi_cosim.engine import fmu

    kept = {Path(d).name for d in fmu._EXTRACTED.values()}  # extracted once per process, removed at its exit
    assert [p.name for p in temp.iterdir() if p.name not in kept] == [], "a temporary folder was left behind"
