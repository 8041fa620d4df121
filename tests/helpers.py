"""Constants the tests share: the repository's root and its scenarios (fixtures stay in conftest.py)."""
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
