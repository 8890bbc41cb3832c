"""Small pieces of the wording the commands print."""

from __future__ import annotations

from typing import Optional


def plural(n: int, noun: str, plural_form: Optional[str] = None) -> str:
    """``"1 topic"``, ``"2 topics"``, ``"0 topics"`` (``plural_form`` for irregular nouns)."""
    return f"{n} {noun if n == 1 else plural_form or noun + 's'}"
