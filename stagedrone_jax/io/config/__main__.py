"""`python -m stagedrone_jax.io.config`: regenerate docs/config_reference.md from the schema."""

from __future__ import annotations

from .reference import DOCS_PATH, write_config_reference

if __name__ == "__main__":  # pragma: no cover
    print(write_config_reference(DOCS_PATH))
