"""The venv the side-by-side speed scripts run their Python side in."""

import os
import subprocess
import sys
from pathlib import Path


def run_in_venv(venv: Path, packages: list[str], script: str) -> None:
    """Re-runs `script` (with this process's arguments) in `venv`, making the venv with
    `packages` from PyPI first if it is not there; returns at once when already inside it."""
    if Path(sys.prefix).resolve() == venv.resolve():
        return
    python = venv / "bin" / "python"
    if not python.exists():
        print(f"making {venv} with {' '.join(packages)}", file=sys.stderr)
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run(
            [str(python), "-m", "pip", "install", "-q", "--disable-pip-version-check", *packages],
            check=True,
        )
    os.execv(str(python), [str(python), script, *sys.argv[1:]])
