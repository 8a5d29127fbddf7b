"""The per-phase bar chart of a batch report, as a PNG (matplotlib, no display needed)."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

from plugins.files import atomic_write_bytes

BARS = (("target in top-K", "target_in_topk"), ("receptacle in top-K", "receptacle_in_topk"),
        ("grasp (of attempts)", "grasp_success"), ("place (of attempts)", "place_success"),
        ("overall", "success_rate"))


def write_chart(summary: dict[str, Any], title: str, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [label for label, _ in BARS]
    values = [summary[key] if summary[key] is not None else 0.0 for _, key in BARS]
    fig, ax = plt.subplots(figsize=(7, 3.6), dpi=110)
    bars = ax.bar(labels, [100 * v for v in values], color=["#4c78a8", "#72b7b2", "#f58518", "#e45756", "#54a24b"])
    for bar, (_, key) in zip(bars, BARS, strict=True):
        text = "n/a" if summary[key] is None else f"{100 * summary[key]:.0f}%"
        ax.annotate(text, (bar.get_x() + bar.get_width() / 2, bar.get_height()), ha="center", va="bottom")
    ax.set_ylim(0, 110)
    ax.set_ylabel("success rate (%)")
    ax.set_title(title, fontsize=10)
    ax.tick_params(axis="x", labelsize=8)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    plt.close(fig)
    atomic_write_bytes(out, buffer.getvalue())
    return out
