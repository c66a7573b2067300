"""``triform experiment replay DIR``: rerun a Monte-Carlo folder's saved failures through ``triform sim``.

Each ``failed/*.yaml`` is an ordinary scenario file whose ``expect`` holds the outcome the batch simulator saw.
Here each runs as ``triform sim FILE`` in a child process (so a run that does not finish can be stopped at
``timeout_s``), and its ``summary.json`` outcome is compared with that expectation; ``DIR/replay.json`` keeps
the tally, which ``triform experiment report`` shows.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import yaml

from agent.errors import ConfigError
from agent.files import write_json


def replay(folder: Path, limit: int = 20, timeout_s: float = 120.0, again: bool = False) -> dict[str, Any]:
    """Replay up to ``limit`` saved failures per group (file-name prefix) and tally the outcomes.

    Files already replayed (same timeout) keep their earlier result unless ``again``.
    """
    files = sorted((folder / "failed").glob("*.yaml")) if (folder / "failed").is_dir() else []
    if not files:
        raise ConfigError(str(folder), ["no failed/*.yaml here: nothing to replay"])
    earlier: dict[str, dict[str, Any]] = {}
    if (folder / "replay.json").is_file() and not again:
        old = json.loads((folder / "replay.json").read_text())
        if old.get("timeout_s") == timeout_s:
            earlier = {r["file"]: r for r in old.get("runs", [])}
    per_group: Counter[str] = Counter()
    rows: list[dict[str, Any]] = []
    for f in files:
        group = f.stem.rsplit("-trial", 1)[0]
        if per_group[group] >= limit:
            continue
        per_group[group] += 1
        if f.name in earlier:
            rows.append(earlier[f.name])
            continue
        spec = yaml.safe_load(f.read_text())
        expected = next(iter(spec.get("expect", {}).values()), None)
        out = folder / "replay" / f.stem
        cmd = [sys.executable, "-m", "triform", "sim", str(f), "--out", str(out), "--no-progress"]
        try:
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
            got = json.loads((out / "summary.json").read_text())["outcome"] if proc.returncode == 0 else "error"
        except subprocess.TimeoutExpired:
            got = "timeout"
        rows.append({"file": f.name, "group": group, "batch": expected, "sim": got, "same": got == expected})
    tally: dict[str, dict[str, int]] = {}
    for r in rows:
        t = tally.setdefault(r["group"], {"replayed": 0, "same": 0, "timeout": 0})
        t["replayed"] += 1
        t["same"] += int(r["same"])
        t["timeout"] += int(r["sim"] == "timeout")
    res = {"timeout_s": timeout_s, "limit_per_group": limit, "groups": tally, "runs": rows}
    write_json(folder / "replay.json", res)
    return res
