"""Tracked text files carry no leftover merge-conflict markers (a stray '=======' under a
README paragraph silently turns it into a heading)."""

import re
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
MARKER = re.compile(r"^(<{7}|={7}|>{7})( |$)", re.M)


def test_no_merge_conflict_markers():
    files = subprocess.run(["git", "ls-files", "*.py", "*.md", "*.yaml", "*.toml", "*.txt", ".ci/run"],
                           cwd=REPO, capture_output=True, text=True, check=True).stdout.split()
    assert len(files) > 50
    bad = [f for f in files if MARKER.search((REPO / f).read_text(errors="replace"))]
    assert bad == []
