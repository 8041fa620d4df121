"""Constants the tests share: the repository's root and its scenarios (fixtures stay in conftest.py)."""
import shutil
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
