"""Problems of a protocol file as "line N: dotted.path: message" (tomllib has no line numbers).

``KeyLines`` maps key paths to lines by a light scan of the TOML text (table headers,
array-of-table counters, dotted keys): good enough to point a lab at the right line.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

Problem = tuple[tuple[str | int, ...], str]
"""(pydantic-style location, message)."""


def message(err: Any) -> str:
    msg = str(err["msg"])
    if err["type"] == "extra_forbidden":
        return "unknown key (not part of the protocol schema)"
    return msg.removeprefix("Value error, ")


def _dotted(loc: tuple[str | int, ...]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def format_problems(path: Path, probs: list[Problem], lines: KeyLines) -> str:
    rows = []
    for loc, msg in probs:
        # A nested validator (the devices' from_mapping) names its own dotted field: use it for the line.
        inner = re.match(r"([A-Za-z_]+(?:\.[A-Za-z_]+)+)\b", msg)
        key = tuple(inner.group(1).split(".")) if inner and loc and inner.group(1).startswith(f"{loc[0]}.") else loc
        ln = lines.find(key)
        rows.append(f"line {ln}: {_dotted(loc)}: {msg}" if ln else f"{_dotted(loc)}: {msg}")
    head = f"{path}: {len(rows)} problem{'s' if len(rows) != 1 else ''}"
    return head + "; " + "; ".join(rows) if len(rows) == 1 else head + "\n  " + "\n  ".join(rows)


class KeyLines:
    """Map key paths of a TOML text to line numbers by a light scan (not a full parser)."""

    _header = re.compile(r"^\s*(\[\[?)\s*([^\]]+?)\s*\]\]?\s*(#.*)?$")
    _key = re.compile(r"^\s*([A-Za-z0-9_\-\.\"' ]+?)\s*=")

    def __init__(self, text: str) -> None:
        self.lines: dict[tuple[str | int, ...], int] = {}
        counters: dict[tuple[str | int, ...], int] = {}
        table: tuple[str | int, ...] = ()
        for n, line in enumerate(text.splitlines(), start=1):
            m = self._header.match(line)
            if m:
                parts = self._split(m.group(2))
                prefix = self._resolve(parts[:-1], counters)
                if m.group(1) == "[[":
                    key = (*prefix, parts[-1])
                    counters[key] = counters.get(key, -1) + 1
                    table = (*key, counters[key])
                else:
                    table = (*prefix, parts[-1])
                self.lines.setdefault(table, n)
                continue
            k = self._key.match(line)
            if k and not line.lstrip().startswith("#"):
                self.lines.setdefault((*table, *self._split(k.group(1))), n)

    @staticmethod
    def _split(dotted: str) -> list[str]:
        return [p.strip().strip("\"'") for p in dotted.split(".")]

    @staticmethod
    def _resolve(parts: list[str], counters: dict[tuple[str | int, ...], int]) -> tuple[str | int, ...]:
        # [conditions.overrides] inside [[conditions]] refers to the latest array element.
        out: tuple[str | int, ...] = ()
        for p in parts:
            out = (*out, p)
            if out in counters:
                out = (*out, counters[out])
        return out

    def find(self, loc: tuple[str | int, ...]) -> int | None:
        for cut in range(len(loc), 0, -1):
            if loc[:cut] in self.lines:
                return self.lines[loc[:cut]]
        return None
