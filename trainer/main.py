"""The main job: ``python -m trainer.main [train flags]`` = the full curriculum with the defaults.

Same flags as ``python -m trainer.train``; when the run directory already holds a checkpoint it resumes it
(so ``make up`` can be re-run after a Ctrl-C and continues where it stopped). Every flag and input file is checked
before torch, the simulator or a wind server start (a bad one: one line naming the flag, exit status 2);
``--check-args`` stops there (exit 0 when all is well), which is what ``scripts/up.sh`` runs before it starts the
wind server.
"""

from __future__ import annotations

import sys

from protocol.cli import InputError, exit_code, report
from trainer.checkpoint_peek import LATEST
from trainer.train_cli import default_run_dir, parse_args, plan_run

PROG = "python -m trainer.main"


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = parse_args(argv, prog=PROG)
        run_dir = default_run_dir(args)
        if not (args.resume or args.resume_from) and (run_dir / LATEST).is_file():
            args.resume = True
            if not args.check_args:
                print(f"{run_dir / LATEST} exists: resuming it")
        plan = plan_run(args)
    except SystemExit as e:          # argparse: --help (0) or its one-line error (2)
        return exit_code(e)
    except InputError as e:
        return report(e)
    if args.check_args:
        return 0
    from trainer.train import run  # torch, rsl-rl and the simulator load from here on

    return run(plan)


if __name__ == "__main__":
    sys.exit(main())
