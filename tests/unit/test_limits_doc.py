"""The limits table of docs/production.md is generated from the settings: it must match them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_limits_table_matches_the_settings() -> None:
    check = subprocess.run([sys.executable, str(ROOT / "scripts" / "limits_table.py"), "--check"], capture_output=True, text=True)
    assert check.returncode == 0, "docs/production.md's limits table is out of date: run python scripts/limits_table.py"
