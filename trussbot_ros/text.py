"""Bounded text for logs and status messages (pure): user-supplied names and reasons are cut
short, so a 100 kB tendon name can neither flood a log nor a status message."""

from __future__ import annotations

from collections.abc import Sequence

#: Longest text (characters) of a rejection reason in a status message or a log line.
MAX_REASON = 200
#: Longest rendering of one user-supplied name inside a reason.
MAX_NAME = 40


def shorten(text: str, limit: int = MAX_REASON) -> str:
    """``text`` on one line, cut to at most ``limit`` characters (ending in '…' when cut)."""
    line = " ".join(str(text)[: 4 * limit + 64].split())
    return line if len(line) <= limit else line[: max(limit - 1, 0)] + "…"


def short_name(name: object, limit: int = MAX_NAME) -> str:
    """repr of a user-supplied name, cut to ``limit`` characters (plus its length when cut)."""
    full = str(name)
    text = repr(full[: limit + 2])
    if len(full) <= limit and len(text) <= limit:
        return text
    return f"{text[: limit - 1]}…({len(full)} chars)"


def short_list(items: Sequence[object], limit: int = 5) -> str:
    """'[a, b, c, … +7 more]' of short names."""
    shown = ", ".join(short_name(i) for i in items[:limit])
    more = f", … +{len(items) - limit} more" if len(items) > limit else ""
    return f"[{shown}{more}]"
