"""plugins.files: the one atomic write. The mode a reader gets, and what a failed write leaves behind."""

from __future__ import annotations

import json
import os
import stat

import pytest

from plugins.files import SECRET_MODE, atomic_write, atomic_write_bytes, atomic_write_json, atomic_write_text


def _mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_every_variant_leaves_an_ordinary_readable_file(tmp_path):
    old = os.umask(0o077)  # the umask that would give mkstemp's 0600 if the helper relied on it
    try:
        atomic_write_bytes(tmp_path / "a.bin", b"\x00\x01")
        atomic_write_text(tmp_path / "b.txt", "héllo")
        atomic_write_json(tmp_path / "sub" / "c.json", {"b": 1, "a": [1.5]}, indent=1, sort_keys=True)
        atomic_write(tmp_path / "d.png", lambda tmp: tmp.write_bytes(b"png"), suffix=".png")
    finally:
        os.umask(old)
    assert (tmp_path / "a.bin").read_bytes() == b"\x00\x01"
    assert (tmp_path / "b.txt").read_text(encoding="utf-8") == "héllo"
    assert (tmp_path / "sub" / "c.json").read_text() == json.dumps({"a": [1.5], "b": 1}, indent=1, sort_keys=True)
    for name in ("a.bin", "b.txt", "sub/c.json", "d.png"):
        assert _mode(tmp_path / name) == 0o644, name
    assert sorted(p.name for p in tmp_path.rglob(".*")) == []


def test_a_secret_stays_private(tmp_path):
    atomic_write_text(tmp_path / "token", "s3cret", mode=SECRET_MODE)
    assert _mode(tmp_path / "token") == 0o600


def test_a_writer_that_fails_half_way_leaves_the_old_file_and_no_temp_file(tmp_path):
    path = tmp_path / "result.json"
    atomic_write_json(path, {"v": 1})

    def half_then_crash(tmp):
        tmp.write_text('{"v": 2, "trunc')
        raise RuntimeError("killed mid-write")

    with pytest.raises(RuntimeError, match="mid-write"):
        atomic_write(path, half_then_crash)
    with pytest.raises(TypeError):  # the serializer raises: nothing is written at all
        atomic_write_json(path, {"v": object()})
    with pytest.raises(ValueError):
        atomic_write_json(path, {"v": float("nan")}, allow_nan=False)
    assert json.loads(path.read_text()) == {"v": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["result.json"]


def test_a_replaced_file_keeps_no_trace_of_the_old_one(tmp_path):
    path = tmp_path / "x.txt"
    atomic_write_text(path, "a much longer first version\n")
    atomic_write_text(path, "short")
    assert path.read_text() == "short"
    assert [p.name for p in tmp_path.iterdir()] == ["x.txt"]
