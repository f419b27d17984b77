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


class TextError(ValueError):
    """Text from a client that is refused: `message` says which field and why (docs/safety.md)."""

    def __init__(self, field: str, why: str) -> None:
        super().__init__(f'"{field}" {why}')
        self.field = field
        self.message = f'"{field}" {why}'


def client_text(value: object, field: str, *, max_bytes: int) -> str:
    """`value` when it is text a client may send, else `TextError`: every door's one rule.

    A string of valid UTF-8 (no lone surrogate: JSON's "\\ud800" decodes to one, and no file,
    log or parquet can hold it), without control characters (`control_character`), non-empty
    after stripping, at most `max_bytes` bytes in UTF-8.
    """
    if not isinstance(value, str):
        raise TextError(field, "must be a string")
    try:
        size = len(value.encode("utf-8"))
    except UnicodeEncodeError as exc:
        code = ord(value[exc.start])
        raise TextError(
            field, f"must be valid UTF-8 text (a lone surrogate U+{code:04X} at {exc.start})"
        ) from None
    if size > max_bytes:
        raise TextError(field, f"is at most {max_bytes} bytes in UTF-8 ({size} given)")
    bad = control_character(value)
    if bad is not None:
        raise TextError(
            field, f"may not contain control characters ({bad}): one line of plain text"
        )
    if not value.strip():
        raise TextError(field, "must be a non-empty string")
    return value


def encoded_size(text: str) -> int:
    """`text`'s size in UTF-8 [bytes] (a lone surrogate counted as its 3 bytes)."""
    return len(text.encode("utf-8", "surrogatepass"))
