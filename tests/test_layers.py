"""The package's layering (DESIGN.md "Where things go") as a test.

``pyproject.toml``'s ``[tool.importlinter]`` contract lists the layers, top first:
recipe, apps (independent) → experts, eval, viz, train, trainers → data, envs → modules, objectives
→ diffusion, nets → the ground floor (_io, _rotation, _checks: they import nothing of the package).
``lint-imports`` builds the import graph (lazy imports inside functions included) and fails
when a module imports one of a higher layer, or one of an independent sibling.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_no_import_runs_up_a_layer():
    exe = shutil.which("lint-imports") or str(Path(sys.executable).with_name("lint-imports"))
    # a missing linter fails (CI installs it with the dev extra): a skip would hide a broken layer
    assert Path(exe).exists(), "import-linter is not installed: pip install -e '.[dev]'"
    path = os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    env = {**os.environ, "PYTHONPATH": path}
    proc = subprocess.run([exe, "--no-cache"], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "1 kept, 0 broken" in proc.stdout, proc.stdout
