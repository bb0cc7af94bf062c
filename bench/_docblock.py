"""Writing a bench script's generated block into docs/benchmarks.md (shared by the benches)."""

from __future__ import annotations

from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"


def write_block(block: str, begin: str, end: str, doc: Path = DOC) -> None:
    """Replace the text between the markers ``begin`` and ``end`` in ``doc`` by ``block``
    (which carries the markers itself), or append ``block`` when the markers are absent."""
    text = doc.read_text(encoding="utf-8") if doc.exists() else "# Benchmarks\n"
    if begin in text and end in text:
        pre, rest = text.split(begin, 1)
        post = rest.split(end, 1)[1]
        text = pre + block + post
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    doc.write_text(text, encoding="utf-8")
