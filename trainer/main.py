"""The main job: ``python -m trainer.main [train flags]`` = the full curriculum with the defaults.

Same flags as ``python -m trainer.train``; when the run directory already holds a checkpoint it resumes it
(so ``make up`` can be re-run after a Ctrl-C and continues where it stopped).
"""

from __future__ import annotations

import sys
from pathlib import Path

from trainer.runner import LATEST
from trainer.train import main as train_main
from trainer.train import parse_args


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parse_args(argv)
    run_dir = Path(args.run_dir or ("runs/quick" if args.quick else "runs/train"))
    if not (args.resume or args.resume_from) and (run_dir / LATEST).exists():
        print(f"{run_dir / LATEST} exists: resuming it")
        argv.append("--resume")
    return train_main(argv)


if __name__ == "__main__":
    sys.exit(main())
