"""Text from clients and from files, made safe: control characters refused or shown escaped."""

from __future__ import annotations

import unicodedata

# Bidirectional overrides and isolates reorder what a terminal or page shows around them.
_BIDI = frozenset("\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069\u200e\u200f")


def _unsafe(ch: str) -> bool:
    return unicodedata.category(ch) in ("Cc", "Zl", "Zp") or ch in _BIDI


def control_character(text: str) -> str | None:
    """A description of the first control character in `text` ("U+001B at 3"), or None."""
    for i, ch in enumerate(text):
        if _unsafe(ch):
            return f"U+{ord(ch):04X} at {i}"
    return None


def printable(text: object) -> str:
    """`text` for a terminal, a log or a page: control characters as \\n, \\x1b, \\u202e."""
    s = str(text)
    if not any(_unsafe(ch) for ch in s):
        return s
    out = []
    for ch in s:
        if not _unsafe(ch):
            out.append(ch)
        elif ch in "\n\r\t":
            out.append({"\n": "\\n", "\r": "\\r", "\t": "\\t"}[ch])
        elif ord(ch) < 0x100:
            out.append(f"\\x{ord(ch):02x}")
        else:
            out.append(f"\\u{ord(ch):04x}")
    return "".join(out)
