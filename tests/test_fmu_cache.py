"""The FMU cache does not grow without bound: an export builds its start-valued FMUs elsewhere, and
`hsi-cosim build --prune` removes what is stale while each structure keeps its newest build."""
import json
import shutil
import zipfile

from helpers import PAPER
from hsi_cosim.cli import main


def _restamped(src, dst, change):
    """A copy of an FMU whose build record is changed (as an FMU built from other sources would have)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename.endswith(".structure.json"):
                info = json.loads(data)
                change(info)
                data = json.dumps(info).encode()
            zout.writestr(item, data)


def test_prune_removes_stale_builds_and_keeps_current_ones(tmp_path, fmu_dir, capsys):
    from fmu_build import build_fmu

    cache = tmp_path / "cache"
    cache.mkdir()
    current = [shutil.copy2(fmu_dir / name, cache) for name in ("DelayLine_w6.fmu", "SwarmPlant_n8_r2.fmu")]
    _restamped(fmu_dir / "HumanOperator.fmu", cache / "HumanOperator.fmu",
               lambda info: info.__setitem__("source_hash", "0" * 64))  # built from older sources
    started = build_fmu("DelayLine", cache, {"width": 6}, start={"T": 0.25})  # an older export's leftover
    (cache / "notes.fmu").write_text("not an archive")
    (cache / ".partial_999999999_MasterArm.fmu").write_bytes(b"half")  # a build whose process died
    (cache / "README.txt").write_text("not ours to remove")
    capsys.readouterr()
    assert main(["build", "--prune", "--out", str(cache)]) == 0
    assert "removed 4 files" in capsys.readouterr().out
    assert sorted(p.name for p in cache.iterdir()) == sorted([*(p.split("/")[-1] for p in map(str, current)),
                                                              "README.txt"])
    assert not started.exists()
    assert main(["build", "--prune", "--out", str(cache)]) == 0 and "removed 0 files" in capsys.readouterr().out
    assert main(["build", "scenarios/none.json", "--prune"]) == 2


def test_an_export_leaves_the_fmu_cache_as_it_was(tmp_path, fmu_dir):
    before = sorted(p.name for p in fmu_dir.iterdir())
    assert main(["--fmu-dir", str(fmu_dir), "export-ssp", str(PAPER), "-o",
                 str(tmp_path / "paper.ssp")]) == 0
    assert sorted(p.name for p in fmu_dir.iterdir()) == before
    with zipfile.ZipFile(tmp_path / "paper.ssp") as zf:
        assert len([n for n in zf.namelist() if n.endswith(".fmu")]) == 7
