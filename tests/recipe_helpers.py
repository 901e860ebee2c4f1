"""Running a recipe script the way a user does: a fresh process in a folder of its own."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import torch

RECIPES = Path(__file__).resolve().parents[1] / "recipes"


def run_recipe(script: str, *args: str, cwd: Path, check: bool = True,
               timeout: int = 600) -> subprocess.CompletedProcess:  # fmt: skip
    """``python recipes/<script> <args>`` in ``cwd``; with ``check`` a failure shows its output."""
    env = dict(os.environ, OMP_NUM_THREADS="1")
    out = subprocess.run([sys.executable, str(RECIPES / script), *args], cwd=cwd, env=env,
                         capture_output=True, text=True, timeout=timeout)  # fmt: skip
    if check and out.returncode != 0:
        raise AssertionError(out.stdout[-2000:] + out.stderr[-4000:])
    return out


def smoke_checkpoint(run_dir: Path, stdout: str, row: str) -> dict:
    """The smoke run printed its results ``row`` and left a 20-step ``last.pt`` holding the loss
    and EMA states; returns that checkpoint."""
    assert row in stdout
    state = torch.load(run_dir / "last.pt", weights_only=False)
    assert state["step"] == 20 and "loss" in state and "emas" in state
    return state
