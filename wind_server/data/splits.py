"""Train / validation / test split BY LAYOUT, stable as new cases arrive.

Each layout (identified by :func:`wind_server.data.cases.layout_key`) is assigned by a seeded hash of its key:
``u = default_rng([salt, int(key, 16) % 2**63]).random()``; train if u < f_train, val if u < f_train + f_val,
else test. A layout keeps its split when the data set grows, and no layout can be in two splits. The split is
saved as JSON (``data/wind_split.json``) with the fractions, salt and the layout keys and case names per split.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

SPLIT_PATH = Path(__file__).resolve().parents[2] / "data" / "wind_split.json"


@dataclass(frozen=True)
class SplitConfig:
    f_train: float = 0.70
    f_val: float = 0.15
    salt: int = 20261214


def assign_split(key: str, cfg: SplitConfig = SplitConfig()) -> str:
    u = np.random.default_rng([cfg.salt, int(key, 16) % 2 ** 63]).random()
    return "train" if u < cfg.f_train else "val" if u < cfg.f_train + cfg.f_val else "test"


def make_split(keys: list[str], names: list[str], cfg: SplitConfig = SplitConfig()) -> dict:
    """{'config', 'train'|'val'|'test': {'layouts': [...], 'cases': [...]}} for the given case keys / names."""
    out: dict = {"config": asdict(cfg)}
    for part in ("train", "val", "test"):
        out[part] = {"layouts": [], "cases": []}
    for key, name in zip(keys, names):
        part = out[assign_split(key, cfg)]
        if key not in part["layouts"]:
            part["layouts"].append(key)
        part["cases"].append(name)
    return out


def save_split(split: dict, path: Path = SPLIT_PATH) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(split, indent=1))
    tmp.replace(path)
