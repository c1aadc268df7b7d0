"""Generated documentation is never stale: the tables of docs/protocol.md that host.gen_docs writes from
the firmware's definition files must equal what it would write now (run as a user would, as a process)."""

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def test_protocol_doc_tables_are_fresh():
    r = subprocess.run([sys.executable, "-m", "host.gen_docs", "--check"], cwd=REPO, capture_output=True, text=True)
    assert r.returncode == 0, f"docs/protocol.md is stale; run: python -m host.gen_docs\n{r.stdout}{r.stderr}"
