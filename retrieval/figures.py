"""PNG figures of an evaluation: Recall@K curves, and a grid of top-k retrieved images per instruction.

The grid follows the paper's qualitative figure: each retrieved image gets a coloured frame — green for
the labelled positive, amber for an unlabeled positive (another view that truly shows the entity),
red for a negative. Both figures are written atomically (temp file + rename).
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from plugins.files import atomic_write

STATUS_COLOURS = {"positive": (40, 170, 60), "unlabeled": (240, 170, 20), "negative": (210, 40, 40)}


def recall_curves_png(curves: dict[str, Sequence[float]], path: Path | str, title: str = "") -> Path:
    """One line per label (e.g. "drc / target / visible"), Recall@K for K = 1..len(curve)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=110)
    for label, values in curves.items():
        ks = np.arange(1, len(values) + 1)
        style = "--" if "label" in label.split(" / ")[-1:] else "-"
        ax.plot(ks, values, style, label=label, linewidth=1.4)
    ax.set_xlabel("K")
    ax.set_ylabel("Recall@K (macro over environments)")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.set_title(title)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    try:
        return atomic_write(path, lambda tmp: fig.savefig(tmp, format="png"))
    finally:
        plt.close(fig)


def topk_grid_png(rows: Sequence[tuple[str, Sequence[tuple[Path | str, str]]]], path: Path | str,
                  tile: int = 128, frame: int = 5) -> Path:
    """`rows`: (caption, [(image path, status)...]) with status in STATUS_COLOURS; one row per query."""
    cols = max((len(items) for _, items in rows), default=1)
    caption_h, legend_h, pad = 34, 22, 4
    cell = tile + 2 * frame + pad
    width = cols * cell + pad
    height = legend_h + len(rows) * (caption_h + cell) + pad
    canvas = Image.new("RGB", (width, height), (255, 255, 255))
    draw = ImageDraw.Draw(canvas)
    x = pad
    for status, colour in STATUS_COLOURS.items():
        draw.rectangle([x, 5, x + 12, 17], fill=colour)
        name = {"positive": "labelled positive", "unlabeled": "unlabeled positive"}.get(status, status)
        draw.text((x + 16, 5), name, fill=(0, 0, 0))
        x += 16 + 7 * len(name) + 16
    y = legend_h
    for caption, items in rows:
        for n, line in enumerate(textwrap.wrap(caption, width=max(20, width // 7))[:2]):
            draw.text((pad, y + 2 + 14 * n), line, fill=(0, 0, 0))
        y += caption_h
        for c, (image_path, status) in enumerate(items):
            x0 = pad + c * cell
            draw.rectangle([x0, y, x0 + tile + 2 * frame - 1, y + tile + 2 * frame - 1],
                           fill=STATUS_COLOURS[status])
            with Image.open(image_path) as im:
                canvas.paste(im.convert("RGB").resize((tile, tile)), (x0 + frame, y + frame))
        y += cell
    return atomic_write(path, lambda tmp: canvas.save(tmp, format="PNG"))
