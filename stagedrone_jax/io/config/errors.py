"""The error a bad config raises: every problem, one line each, naming the file and dotted key."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["ConfigError", "ConfigIssue"]


@dataclass(frozen=True)
class ConfigIssue:
    """One validation problem: the dotted key it concerns and a self-contained message."""

    key: str
    message: str


class ConfigError(Exception):
    """An invalid configuration.

    Attributes:
        file: the config file (or the ``source`` label given to :func:`parse_config`).
        key: dotted key of the first problem (``""`` for file-level problems such as syntax).
        message: all problems, one per line (the first line is the first problem).
        issues: every problem as a :class:`ConfigIssue`.
        line: line number for TOML syntax errors, else ``None``.
    ``str(err)`` prefixes every line with the file name, ready for a CLI to print.
    """

    def __init__(
        self,
        file: str | os.PathLike[str],
        key: str,
        message: str,
        issues: Sequence[ConfigIssue] = (),
        line: int | None = None,
    ) -> None:
        self.file = str(file)
        self.key = key
        self.message = message
        self.issues = tuple(issues) if issues else (ConfigIssue(key, message),)
        self.line = line
        text = "\n".join(f"{self.file}: {ln}" for ln in message.splitlines() or [""])
        super().__init__(text)

    @classmethod
    def from_issues(
        cls, file: str | os.PathLike[str], issues: Sequence[ConfigIssue]
    ) -> ConfigError:
        """Build one error that lists every issue, one per line."""
        return cls(file, issues[0].key, "\n".join(i.message for i in issues), issues)
