"""Where the package's own data files live (the lowest layer: imports nothing of the package)."""

from __future__ import annotations

import pathlib

PACKAGE_DIR = pathlib.Path(__file__).resolve().parent
#: shipped measurements and tables, each folder with its SOURCE.md citation
DATA_DIR = PACKAGE_DIR / "data"
#: the paper cases and the verification case, as configs
CONFIGS_DIR = PACKAGE_DIR / "configs"
#: The paper cases the reports cover (names of configs in CONFIGS_DIR).
PAPER_CASES = ("paper_7kg", "paper_15kg", "paper_25kg", "m300_payload", "m300_no_payload")
