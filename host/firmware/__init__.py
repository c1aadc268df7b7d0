"""The one reader of the firmware sources (``firmware/``): its definition tables, constants and core library.

Everything the host knows about the firmware -- message ids, codes, the parameter table, the tick, the baud
rate -- is read from ``firmware/src`` here and nowhere else.  The package is meant to be installed editable
from the repository, so the firmware sources are found next to it.
"""
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
FIRMWARE_DIR = REPO_ROOT / "firmware"
FIRMWARE_SRC = FIRMWARE_DIR / "src"
