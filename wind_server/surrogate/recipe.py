"""The surrogate's training recipe for the device it trains on: ``--recipe auto|base|large``.

``base`` is v0.6's recipe as the 2-core development CPU can train it (``ModelConfig``'s width, ``TrainConfig``'s
epochs: ~1.5 M parameters, ~1 h). ``large`` triples every level's width (``base_channels`` and the cap
``max_channels`` x 3: ~9x the parameters, the 3x3 convolutions' weights growing with the square of the width), doubles the epochs and
quadruples the batch (a GPU's throughput wants larger batches; the learning rate is kept, the one-cycle schedule
re-spreads over the longer run). ``auto`` takes ``large`` on a GPU and ``base`` on the CPU, so a CPU run is
exactly the recipe it was (tested). Applies to new runs built from flags; ``--init-from`` and ``--resume`` keep
their model's config.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

RECIPES = ("auto", "base", "large")
LARGE_WIDTH_X = 3
LARGE_EPOCHS_X = 2
LARGE_BATCH_X = 4


def recipe_for(recipe: str, device: str) -> str:
    """``base`` or ``large`` for ``--recipe`` on the resolved ``device`` (``cpu`` / ``cuda:N``)."""
    if recipe not in RECIPES:
        raise ValueError(f"--recipe {recipe!r}: expected one of {RECIPES}")
    if recipe == "auto":
        return "large" if str(device).startswith("cuda") else "base"
    return recipe


def scale_recipe(mcfg: Any, tcfg: Any, recipe: str) -> tuple[Any, Any]:
    """(model config, train config) of ``recipe`` (``base``: unchanged) from the base ones."""
    if recipe == "base":
        return mcfg, tcfg
    if recipe != "large":
        raise ValueError(f"recipe {recipe!r}: expected base or large (resolve auto with recipe_for)")
    return (replace(mcfg, base_channels=mcfg.base_channels * LARGE_WIDTH_X,
                    max_channels=mcfg.max_channels * LARGE_WIDTH_X),
            replace(tcfg, epochs=tcfg.epochs * LARGE_EPOCHS_X, batch_size=tcfg.batch_size * LARGE_BATCH_X))
