"""How the tools word counts and cut text for people: ``1 formulation``, ``2 formulations``;
a long text cut at a word boundary with an ellipsis."""

from __future__ import annotations


def plural(n: int, noun: str, many: str | None = None) -> str:
    """``"1 failure"``, ``"3 failures"`` (``many``: an irregular plural, default ``noun + "s"``)."""
    return f"{n} {noun if n == 1 else (many or noun + 's')}"


def shorten(text: str, width: int) -> str:
    """``text`` on one line, cut at the last word boundary before ``width`` characters with an
    ellipsis (never mid-word; a single longer word is cut with the ellipsis)."""
    flat = " ".join(text.split())
    if len(flat) <= width:
        return flat
    cut = flat[: max(1, width - 1)]
    if " " in cut:
        cut = cut[: cut.rfind(" ")]
    return cut.rstrip(" ,;:") + "…"
