"""Run folders: files other processes read while the primary writes them."""

from __future__ import annotations

import json
import threading

from jaxdt import runs


def test_write_json_is_atomic_for_a_concurrent_reader(tmp_path):
    """A distributed run's other processes read config.json while the primary rewrites it: a
    reader must see a whole file (the old one or the new one), never a truncated one."""
    path = tmp_path / "config.json"
    big = {"rows": [{"k": i, "v": [0.5] * 50} for i in range(200)]}  # ~130 kB
    runs.write_json(path, big)
    stop, bad = threading.Event(), []

    def read():
        while not stop.is_set():
            try:
                json.loads(path.read_text())
            except json.JSONDecodeError as e:
                bad.append(e)

    reader = threading.Thread(target=read)
    reader.start()
    try:
        for _ in range(40):
            runs.write_json(path, big)
    finally:
        stop.set()
        reader.join()
    assert not bad, f"{len(bad)} reads saw a partial file: {bad[0]}"
    assert json.loads(path.read_text()) == big
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.json"]  # no temporary left
