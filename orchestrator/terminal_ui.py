"""`fetchcarry answer BATCH`: a person answers the `terminal` selector's asks at a prompt.

For each waiting ask it prints the instruction, both top-K lists (index, rank, image path) and the path
of a contact-sheet PNG to open, then reads the target's and the receptacle's index, or `none`.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TextIO

from orchestrator.asks import Asks
from orchestrator.contact_sheet import contact_sheet
from orchestrator.store import Store

MODES = ("target", "receptacle")


def _read_choice(mode: str, ids: list[str], stdin: TextIO, stdout: TextIO) -> str | None:
    while True:
        stdout.write(f"{mode}: index 1-{len(ids)} or 'none': ")
        stdout.flush()
        line = stdin.readline()
        if not line:
            raise EOFError
        text = line.strip().lower()
        if text in ("none", "n"):
            return None
        if text.isdigit() and 1 <= int(text) <= len(ids):
            return ids[int(text) - 1]
        stdout.write(f"  not a choice: {text!r}\n")


def answer_one(asks: Asks, batch_id: str, ask: dict, sheet_dir: Path, stdin: TextIO, stdout: TextIO) -> str:
    request = ask["request"]
    images = request["images"]
    lists = {m: [i for i, _ in request["rankings"][m]["items"]] for m in MODES}
    sheet = contact_sheet([(f"{m} top-{len(ids)}", [(f"{n}", images[i]["path"]) for n, i in enumerate(ids, 1)])
                           for m, ids in lists.items()], sheet_dir / f"{batch_id}-{ask['episode_id']}.png")
    stdout.write(f"\nepisode {ask['episode_id']}: {request['instruction']}\n")
    for mode, ids in lists.items():
        stdout.write(f"  {mode} candidates:\n")
        for n, image_id in enumerate(ids, 1):
            stdout.write(f"    {n:>2}  rank {n:>2}  {images[image_id]['path']}\n")
    stdout.write(f"  contact sheet: {sheet}\n")
    chosen = {mode: _read_choice(mode, ids, stdin, stdout) for mode, ids in lists.items()}
    answer = asks.answer(batch_id, ask["episode_id"], chosen["target"], chosen["receptacle"])
    stdout.write(f"  {answer.status}\n")
    stdout.flush()
    return answer.status


def answer_loop(store: Store, batch_id: str, sheet_dir: Path, stdin: TextIO, stdout: TextIO,
                poll_s: float = 0.3) -> int:
    """Answer asks until the batch has finished (or input ends). Returns how many were answered."""
    asks = Asks(store)
    total = len(store.episode_ids(batch_id))
    answered = 0
    stdout.write(f"answering batch {batch_id}; waiting for episodes to ask...\n")
    stdout.flush()
    try:
        while sum(store.counts(batch_id).values()) < total:
            pending = asks.pending(batch_id, "terminal")
            if not pending:
                time.sleep(poll_s)
                continue
            answer_one(asks, batch_id, pending[0], sheet_dir, stdin, stdout)
            answered += 1
    except (EOFError, KeyboardInterrupt):
        stdout.write("\nstopped answering\n")
    return answered
