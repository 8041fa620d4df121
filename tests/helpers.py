"""Constants the tests share: the repository's root and its scenarios (fixtures stay in conftest.py), and the
Fast DDS peers' build."""
import shutil
import subprocess
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
PAPER = SCENARIOS / "paper_5ms.json"  # the paper scenario at 5 ms: the tests' short runs (paper.json is at 1 ms)


@contextmanager
def third_party_leftovers(*patterns: str) -> Iterator[None]:
    """Remove, when the block ends, what a tool not ours leaves in TMPDIR (entries matching ``patterns``
    that appeared during the block): Ecos keeps its extracted SSPs, FMPy's simulate_ssp its FMUs."""
    temp = Path(tempfile.gettempdir())

    def present() -> set[Path]:
        return {p for pattern in patterns for p in temp.glob(pattern)}

    before = present()
    try:
        yield
    finally:
        for path in present() - before:
            shutil.rmtree(path, ignore_errors=True)


_FASTDDS: dict[str, tuple[subprocess.Popen | None, Path]] = {}  # the peers' builds, started together


def build_fastdds(source: str, folder: Path) -> Path:
    """A Fast DDS peer of tests/native compiled into ``folder`` (Debian's libfastrtps-dev 2.9, which .ci/run
    installs); the test is skipped, saying why, where that is not installed. The first call starts every peer's
    build at once (one core each), the later ones wait for theirs."""
    import pytest

    if not Path("/usr/include/fastdds/dds/domain/DomainParticipant.hpp").is_file() or not shutil.which("g++"):
        pytest.skip("g++ and Debian's libfastrtps-dev (Fast DDS 2.9) are not installed: .ci/run installs them")
    if not _FASTDDS:
        for path in sorted((ROOT / "tests" / "native").glob("fastdds_*.cpp")):
            out = folder / path.stem
            _FASTDDS[path.name] = (subprocess.Popen(
                ["g++", "-std=c++17", "-O1", "-o", str(out), str(path), "-lfastrtps", "-lfastcdr"],
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True), out)
    build, out = _FASTDDS[source]
    if build is not None:
        _, err = build.communicate(timeout=300)
        assert build.returncode == 0, err[-3000:]
        _FASTDDS[source] = (None, out)
    return out
