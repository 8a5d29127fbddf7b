"""A contact sheet: the top-K images of a list side by side, numbered, as one PNG a person can open."""

from __future__ import annotations

import io
from pathlib import Path

from PIL import Image, ImageDraw

from plugins.files import atomic_write_bytes

TILE = 160
LABEL_H = 18


def contact_sheet(rows: list[tuple[str, list[tuple[str, str]]]], out: Path, columns: int = 5) -> Path:
    """`rows`: (title, [(label, image path), ...]) per list. Unreadable images become grey tiles."""
    height = 0
    layout = []
    for title, items in rows:
        n_rows = max(1, -(-len(items) // columns))
        layout.append((title, items, height))
        height += LABEL_H + n_rows * (TILE + LABEL_H)
    sheet = Image.new("RGB", (columns * TILE, max(height, 1)), "white")
    draw = ImageDraw.Draw(sheet)
    for title, items, top in layout:
        draw.text((4, top + 2), title, fill="black")
        for i, (label, path) in enumerate(items):
            x, y = (i % columns) * TILE, top + LABEL_H + (i // columns) * (TILE + LABEL_H)
            try:
                with Image.open(path) as im:
                    tile = im.convert("RGB").resize((TILE - 4, TILE - 4))
            except (OSError, ValueError):
                tile = Image.new("RGB", (TILE - 4, TILE - 4), (170, 170, 170))
            sheet.paste(tile, (x + 2, y + 2))
            draw.text((x + 4, y + TILE), label, fill="black")
    buffer = io.BytesIO()
    sheet.save(buffer, format="PNG")
    atomic_write_bytes(out, buffer.getvalue())
    return out
