"""Reading training checkpoints safely: ``torch.load(weights_only=True)`` only, and named errors.

A checkpoint of ``trainer.train`` is ONE file (``latest.pt``, written to a temporary name and renamed, so it is
never half-written) that holds everything a resume needs: the actor, critic and optimiser states, ``iter`` and
``infos`` (curriculum state, train config, sim config, last metrics). ``latest.json`` beside it is a readable copy
of ``infos`` for people and tools; the trainer itself reads the ``.pt``.

Why ``weights_only``: a ``.pt`` is a pickle, and unpickling an arbitrary file runs whatever code it names (rsl-rl's
``OnPolicyRunner.load`` uses ``weights_only=False``). Ours hold tensors and plain data only, so the restricted
loader reads them all, and a file that needs more is refused before anything of it runs.
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path
from typing import Any

import torch


class CheckpointError(ValueError):
    """A checkpoint file is missing, empty, not a torch archive, or holds more than tensors and plain data."""


def read_checkpoint(path: str | Path, map_location: str | None = None) -> dict[str, Any]:
    """The checkpoint dict of ``path`` (``weights_only=True``); raises :class:`CheckpointError` naming the file."""
    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"{p}: no such checkpoint file")
    if p.stat().st_size == 0:
        raise CheckpointError(f"{p}: the file is empty (an interrupted copy?)")
    if not zipfile.is_zipfile(p):
        raise CheckpointError(f"{p}: not a torch checkpoint (expected the zip archive torch.save writes)")
    try:
        data = torch.load(p, weights_only=True, map_location=map_location)
    except pickle.UnpicklingError:     # torch's text suggests weights_only=False: the unsafe way, not repeated
        raise CheckpointError(f"{p}: refused: it holds Python objects beyond tensors and plain data, and loading "
                              "them could run code; only checkpoints written by trainer.train are read") from None
    except (RuntimeError, EOFError, zipfile.BadZipFile) as e:
        raise CheckpointError(f"{p}: unreadable torch checkpoint ({str(e).splitlines()[0][:160]})") from None
    if not isinstance(data, dict):
        raise CheckpointError(f"{p}: expected a dict of states, got {type(data).__name__}")
    return data


def checkpoint_meta(path: str | Path) -> dict[str, Any]:
    """``{"iteration": ..., **infos}`` of a training checkpoint, read from the ``.pt`` itself (the same layout as
    the ``.json`` copy beside it); raises :class:`CheckpointError` when it was not written by trainer.train."""
    data = read_checkpoint(path)
    infos = data.get("infos")
    if not isinstance(infos, dict) or "train_config" not in infos or "curriculum" not in infos:
        raise CheckpointError(f"{path}: not written by trainer.train (no train_config / curriculum in its infos)")
    return {"iteration": int(data.get("iter", 0)), **infos}


def truncate_metrics(path: str | Path, iteration: int) -> int:
    """Drop the lines of a ``metrics.jsonl`` with ``"iteration" >= iteration`` (iterations a resume runs again);
    returns how many were dropped. Atomic (temporary file + rename); a missing file is left alone."""
    import json
    import os

    p = Path(path)
    if not p.is_file():
        return 0
    keep, dropped = [], 0
    for line in p.read_text(encoding="utf-8").splitlines():
        try:
            it = int(json.loads(line).get("iteration", -1))
        except (ValueError, AttributeError):
            dropped += 1                      # a torn last line of a killed run
            continue
        if it >= iteration:
            dropped += 1
        else:
            keep.append(line)
    if dropped:
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text("".join(k + "\n" for k in keep), encoding="utf-8")
        os.replace(tmp, p)
    return dropped
