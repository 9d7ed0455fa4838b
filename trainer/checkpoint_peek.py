"""A training checkpoint's plain data (iteration, curriculum, train config), read without torch.

The command line checks a resumed run's config before torch is imported (``trainer.train_checks``), so it reads
the ``.pt`` itself (never the ``.json`` copy beside it) with a restricted unpickler: the tensors are left as
placeholders (their storages are never read), ``collections.OrderedDict`` is the only class built, and a pickle
that names anything else (a function that would run, e.g. ``os.system``) is refused before any of it runs, as
``torch.load(weights_only=True)`` refuses it in ``trainer.checkpoint``.
"""

from __future__ import annotations

import collections
import io
import pickle
import zipfile
from pathlib import Path
from typing import Any

LATEST = "latest.pt"
"""The checkpoint of a run directory (``<run-dir>/latest.pt``)."""

# what torch.save writes for tensors and modules' state dicts (the names torch's weights_only loader allows)
_TORCH_MODULES = ("torch", "torch._utils", "torch._tensor", "torch.serialization")


class _Placeholder:
    """Stands for a tensor or a storage class: accepts any arguments and state, holds nothing."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        pass

    def __call__(self, *args: Any, **kwargs: Any) -> "_Placeholder":
        return _Placeholder()

    def __setstate__(self, state: Any) -> None:
        pass


class _InfosUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if (module, name) == ("collections", "OrderedDict"):
            return collections.OrderedDict
        if module in _TORCH_MODULES and (name.endswith("Storage") or name.startswith("_rebuild") or name in (
                "Size", "device", "dtype") or name in _DTYPES):
            return _Placeholder()
        raise pickle.UnpicklingError(f"{module}.{name}")

    def persistent_load(self, pid: Any) -> Any:
        return None


_DTYPES = ("float32", "float64", "float16", "bfloat16", "int64", "int32", "int16", "int8", "uint8", "bool")


class PeekError(ValueError):
    """The file is not a readable training checkpoint; the message says why (and names the file)."""


def peek_checkpoint(path: str | Path) -> dict[str, Any]:
    """``{"iteration": ..., **infos}`` of a training checkpoint, like ``trainer.checkpoint.checkpoint_meta`` but
    without torch; raises :class:`PeekError` naming the file."""
    p = Path(path)
    if not p.is_file():
        raise PeekError(f"{p}: no such checkpoint file" + (" (a directory)" if p.is_dir() else ""))
    if p.stat().st_size == 0:
        raise PeekError(f"{p}: the file is empty (an interrupted copy?)")
    if not zipfile.is_zipfile(p):
        raise PeekError(f"{p}: not a torch checkpoint (expected the zip archive torch.save writes)")
    try:
        with zipfile.ZipFile(p) as z:
            pkl = [n for n in z.namelist() if n.endswith("/data.pkl") or n == "data.pkl"]
            if not pkl:
                raise PeekError(f"{p}: a zip archive, but no torch checkpoint in it (no data.pkl)")
            blob = z.read(pkl[0])
        data = _InfosUnpickler(io.BytesIO(blob)).load()
    except pickle.UnpicklingError:
        raise PeekError(f"{p}: refused: it holds Python objects beyond tensors and plain data, and loading them "
                        "could run code; only checkpoints written by trainer.train are read") from None
    except (EOFError, zipfile.BadZipFile, ValueError, TypeError, AttributeError, IndexError, KeyError) as e:
        if isinstance(e, PeekError):
            raise
        raise PeekError(f"{p}: unreadable torch checkpoint ({str(e).splitlines()[0][:160] if str(e) else e!r})"
                        ) from None
    infos = data.get("infos") if isinstance(data, dict) else None
    if not isinstance(infos, dict) or "train_config" not in infos or "curriculum" not in infos:
        raise PeekError(f"{p}: not written by trainer.train (no train_config / curriculum in its infos)")
    return {"iteration": int(data.get("iter", 0)), **infos}
