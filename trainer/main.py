"""The main job: ``python -m trainer.main [train flags]`` = the full curriculum with the defaults.

Same flags as ``python -m trainer.train``; when the run directory already holds a checkpoint it resumes it
(so ``make up`` can be re-run after a Ctrl-C and continues where it stopped). Every flag and input file is checked
before torch, the simulator or a wind server start (a bad one: one line naming the flag, exit status 2);
``--check-args`` stops there (exit 0 when all is well), which is what ``scripts/up.sh`` runs before it starts the
wind server.
"""

from __future__ import annotations

import sys

from trainer.train import main as train_main

PROG = "python -m trainer.main"


def main(argv: list[str] | None = None) -> int:
    return train_main(argv, prog=PROG, auto_resume=True)


if __name__ == "__main__":
    sys.exit(main())
