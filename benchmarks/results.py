"""Writing a benchmark's result: one JSON file, its folder made, the path printed."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any


def write_result(res: dict[str, Any], path: str | Path) -> Path:
    """Write ``res`` as indented JSON (trailing newline) to ``path``, creating its folder; prints and returns it."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=1) + "\n")
    print(f"wrote {out}")
    return out
