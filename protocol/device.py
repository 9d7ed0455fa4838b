"""Which torch device a command runs on: ``--device auto|cpu|cuda|cuda:N``, one resolver for every command line.

    device_problem("cuda:1")          # None: well formed (syntax only; torch is not imported)
    resolve_device("auto")            # "cuda:0" where torch sees a GPU, else "cpu"
    resolve_device("cuda")            # "cuda:0", or DeviceError "--device cuda: no GPU ..." on a CPU-only machine

Two steps, so that a command line refuses a malformed value before torch loads (``device_problem`` and
``parse_device``, the argparse ``type=``, import nothing), and refuses a GPU that is not there with one line
naming the flag (``resolve_device`` imports torch only then). ``auto`` takes the first GPU torch sees
(``torch.cuda.is_available()``), else the CPU; ``cuda`` means ``cuda:0``. The simulator's tensors always stay on
the CPU: each command moves them to its device where they meet the network (the pilot, the learner).

Imports only the standard library at module level (tested).
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Callable

DEVICE_CHOICES = ("auto", "cpu", "cuda", "cuda:N")
DEVICE_EXPECTED = "auto, cpu, cuda or cuda:N (N = a GPU index >= 0)"
_DEVICE = re.compile(r"^(auto|cpu|cuda(:\d+)?)$")


class DeviceError(ValueError):
    """The device asked for does not exist here; the message names the flag, the value and what to use instead."""


def device_problem(text: object) -> str | None:
    """None for a well-formed device (auto, cpu, cuda, cuda:N), else what is expected. No torch import."""
    if isinstance(text, str) and _DEVICE.match(text.strip().lower()):
        return None
    return DEVICE_EXPECTED


def parse_device(text: str) -> str:
    """``argparse`` ``type=`` of a ``--device`` flag: the normalised text (lower case); a malformed one is an
    argparse error ('expected auto, cpu, cuda or cuda:N ...')."""
    if device_problem(text) is not None:
        raise argparse.ArgumentTypeError(f"expected {DEVICE_EXPECTED}, got {text!r}")
    return text.strip().lower()


def is_cuda(device: str) -> bool:
    """True for ``cuda`` / ``cuda:N`` (a resolved or requested device string)."""
    return str(device).startswith("cuda")


def gpu_count() -> int:
    """GPUs torch can use here (0 on a CPU-only build or a machine without a GPU). Imports torch."""
    import torch

    return int(torch.cuda.device_count()) if torch.cuda.is_available() else 0


def _why_no_gpu() -> str:
    import torch

    build = getattr(torch.version, "cuda", None)
    if not build:
        return f"this torch ({torch.__version__}) is a CPU-only build"
    return f"torch {torch.__version__} (CUDA {build}) sees no GPU"


def resolve_device(text: str, flag: str = "--device", gpus: int | Callable[[], int] | None = None) -> str:
    """``cpu`` or ``cuda:N`` for a requested device (``auto`` -> the first GPU when there is one, else ``cpu``).

    ``gpus``: the GPU count (or a function giving it) instead of asking torch, for tests. Raises ``DeviceError``
    naming ``flag`` for a malformed value, for ``cuda`` where no GPU is visible and for an index past the last GPU.
    """
    problem = device_problem(text)
    if problem is not None:
        raise DeviceError(f"{flag} {text!r}: expected {problem}")
    spec = text.strip().lower()
    if spec == "cpu":
        return "cpu"
    n = gpu_count() if gpus is None else (gpus() if callable(gpus) else int(gpus))
    if spec == "auto":
        return "cuda:0" if n > 0 else "cpu"
    index = int(spec.split(":", 1)[1]) if ":" in spec else 0
    if n == 0:
        why = _why_no_gpu() if gpus is None else "no GPU is visible"
        raise DeviceError(f"{flag} {spec}: no GPU here ({why}); use {flag} cpu, or {flag} auto (a GPU when "
                          "there is one, else the CPU)")
    if index >= n:
        raise DeviceError(f"{flag} {spec}: there {'is' if n == 1 else 'are'} {n} GPU{'s' if n != 1 else ''} here "
                          f"(cuda:0 to cuda:{n - 1}); use one of those, or {flag} auto")
    return f"cuda:{index}"


def add_device_arg(parser: argparse.ArgumentParser, default: str = "auto", what: str = "the network") -> None:
    """Add ``--device`` (checked for form at parse time; resolve it with ``resolve_device(args.device)``)."""
    parser.add_argument("--device", type=parse_device, default=default, metavar="auto|cpu|cuda[:N]",
                        help=f"where {what} runs: auto = the first GPU torch sees, else the CPU; cuda = cuda:0 "
                             f"(default {default})")
