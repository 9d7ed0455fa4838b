"""Starting OpenFOAM tools: environment, missing-install detection, logs, wall and CPU time per run."""

from __future__ import annotations

import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

REQUIRED_TOOLS = ("blockMesh", "topoSet", "subsetMesh", "postProcess", "simpleFoam", "pimpleFoam")
DEFAULT_PROJECT_DIR = "/usr/share/openfoam"


class CfdError(RuntimeError):
    """A CFD case failed; the message names the tool, the case folder and the log to read."""


class OpenFoamMissingError(CfdError):
    """OpenFOAM binaries are not installed or not on PATH."""


def foam_env(cwd: Path | None = None) -> dict[str, str]:
    """The process environment plus what Debian's OpenFOAM needs (WM_PROJECT_DIR; PWD matching ``cwd``)."""
    env = dict(os.environ)
    env.setdefault("WM_PROJECT_DIR", DEFAULT_PROJECT_DIR)
    if cwd is not None:
        env["PWD"] = str(Path(cwd).resolve())
    return env


def check_openfoam(path: str | None = None) -> dict[str, str]:
    """Locate the OpenFOAM tools (on ``path`` or $PATH) and the etc directory.

    Returns ``{tool: absolute path}``. Raises OpenFoamMissingError with the install command when anything is missing.
    """
    found = {t: shutil.which(t, path=path) for t in REQUIRED_TOOLS}
    missing = [t for t, p in found.items() if p is None]
    if missing:
        raise OpenFoamMissingError(
            f"OpenFOAM not found: {', '.join(missing)} not on PATH. Install Debian's OpenFOAM v1912 with "
            "`apt-get install -y openfoam` (the tools land in /usr/bin), then rerun.")
    etc = Path(foam_env().get("WM_PROJECT_DIR", DEFAULT_PROJECT_DIR)) / "etc" / "controlDict"
    if not etc.is_file():
        raise OpenFoamMissingError(
            f"OpenFOAM's etc/controlDict not found under WM_PROJECT_DIR ({etc.parent.parent}); set "
            f"WM_PROJECT_DIR=/usr/share/openfoam or reinstall with `apt-get install -y openfoam`.")
    return {t: str(p) for t, p in found.items()}


@dataclass
class ToolRun:
    """Result of one tool run: wall and CPU (user + sys) seconds, and the log path."""

    wall_s: float
    cpu_s: float
    log: Path


def run_tool(args: list[str], case: Path, log_name: str, timeout_s: float = 3600.0) -> ToolRun:
    """Run an OpenFOAM tool in ``case`` with its output to ``case/log_name``.

    Raises CfdError (with the log path) on a non-zero exit, a signal or a timeout.
    """
    import subprocess

    case = Path(case)
    log = case / log_name
    t0 = time.perf_counter()
    with open(log, "w") as fh:
        try:
            proc = subprocess.Popen(args, cwd=case, env=foam_env(case), stdout=fh, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL)
        except FileNotFoundError:
            raise OpenFoamMissingError(
                f"{args[0]}: not found. Install OpenFOAM with `apt-get install -y openfoam`.") from None
        try:
            while True:
                pid, status, ru = os.wait4(proc.pid, os.WNOHANG)
                if pid:
                    break
                if time.perf_counter() - t0 > timeout_s:
                    proc.kill()
                    os.wait4(proc.pid, 0)
                    raise CfdError(f"{args[0]} ran past {timeout_s:.0f} s in {case}; see log {log}")
                time.sleep(0.05)
        except BaseException:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            raise
    proc.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        tail = _tail(log)
        raise CfdError(f"{args[0]} failed (exit {proc.returncode}) in {case}; see log {log}\n{tail}")
    return ToolRun(wall, ru.ru_utime + ru.ru_stime, log)


def _tail(log: Path, n: int = 8) -> str:
    try:
        lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return "\n".join("    " + ln for ln in lines[-n:])
