"""The one reader of the firmware sources (``firmware/``): its definition tables, constants and core library.

Everything the host knows about the firmware -- message ids, codes, the parameter table, the tick, the baud
rate -- is read from ``firmware/src`` here and nowhere else.

``firmware/`` in the repository is the files' one home.  Run from a checkout (the editable install of
``make setup``, or ``PYTHONPATH=.``), the checkout's own ``firmware/`` is read.  An installed package (``pip
install .``, a wheel) carries copies made at build time under ``host/_firmware/`` (pyproject.toml's
force-include), read when there is no checkout around the package.
"""

from pathlib import Path

PACKAGE_ROOT = Path(__file__).resolve().parents[1]  # host/
REPO_ROOT = PACKAGE_ROOT.parent  # the checkout, when this is one
PACKAGED_FIRMWARE_DIR = PACKAGE_ROOT / "_firmware"  # the wheel's copy of firmware/


def _is_checkout(root: Path) -> bool:
    return (root / "pyproject.toml").is_file() and (root / "firmware" / "src" / "core.h").is_file()


IS_CHECKOUT = _is_checkout(REPO_ROOT)
"""True when the package runs from a repository checkout (its firmware/src present next to host/)."""

FIRMWARE_DIR = REPO_ROOT / "firmware" if IS_CHECKOUT else PACKAGED_FIRMWARE_DIR
FIRMWARE_SRC = FIRMWARE_DIR / "src"
