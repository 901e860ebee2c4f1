"""The README and the guides in docs/: their code runs and their links and scripts exist.

Each ```python block in README.md and docs/*.md is one of three kinds:

- run here: each file's blocks in order, in one namespace (a block may use an earlier one's names);
- marked ``<!-- run by tests/FILE.py::TEST -->`` on the line before it: that test reads the block
  from the guide and runs it (with a small dataset or fewer steps);
- opening with a ``# needs ...`` comment: it needs data or a trained checkpoint and says which.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
GUIDES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
_FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)
_RUN_BY = re.compile(r"<!-- run by (tests/[\w/]+\.py)::(\w+) -->\s*$")


def python_blocks(path: Path) -> list[tuple[str, str | None]]:
    """``(code, marker)`` for each ```python block of ``path``; marker is the line before it
    when that line is a ``<!-- run by ... -->`` comment."""
    text = path.read_text()
    blocks = []
    for match in _FENCE.finditer(text):
        if match.group(1) != "python":
            continue
        before = text[: match.start()].rstrip("\n").rsplit("\n", 1)[-1]
        blocks.append((match.group(2), before if _RUN_BY.match(before) else None))
    return blocks


def run_guide(path: Path) -> dict:
    """Run the unmarked, self-contained blocks of ``path`` in order in one namespace."""
    scope: dict = {"__name__": f"guide_{path.stem}"}
    for code, marker in python_blocks(path):
        if marker is None and not code.startswith("# needs"):
            exec(compile(code, str(path.relative_to(ROOT)), "exec"), scope)
    return scope


def _name(path: Path) -> str:
    return str(path.relative_to(ROOT))


@pytest.mark.parametrize("path", GUIDES, ids=_name)
def test_every_python_block_is_run_or_says_what_it_needs(path):
    for _code, marker in python_blocks(path):
        if marker is None:
            continue
        test_file, test_name = _RUN_BY.match(marker).groups()
        source = (ROOT / test_file).read_text()
        assert f"def {test_name}(" in source, f"{_name(path)}: {marker} names no test"
        assert path.name in source, f"{test_file} does not read {_name(path)}"


@pytest.mark.parametrize("path", GUIDES, ids=_name)
def test_links_and_named_scripts_exist(path):
    text = path.read_text()
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):
        if not re.match(r"\w+://", target):
            assert (path.parent / target).exists(), f"{_name(path)} links to missing {target}"
    for script in set(re.findall(r"\b((?:recipes|benchmarks|tests)/[\w/]+\.(?:py|yaml))", text)):
        assert (ROOT / script).exists(), f"{_name(path)} names missing {script}"


def test_ci_runs_the_readmes_set_up_and_test_commands():
    """.ci/run is what CI runs: the README's install steps, then exactly its test command."""
    (setup,) = [code for lang, code in _FENCE.findall((ROOT / "README.md").read_text())
                if lang == "bash" and "pip install" in code]
    commands = [line for line in setup.splitlines() if line and not line.startswith("#")]
    install, test = commands
    ci = (ROOT / ".ci" / "run").read_text()
    assert test in ci.splitlines()
    for step in install.split(" && "):
        if step.startswith("pip install "):  # CI adds -q
            assert step.replace("pip install ", "pip install -q ") in ci, step


# guides whose blocks a test below runs and checks; the others' run in the generic test
CHECKED = {"README.md", "training_loop.md", "data.md"}


@pytest.mark.parametrize("path", [p for p in GUIDES if p.name not in CHECKED], ids=_name)
def test_unmarked_blocks_of_the_other_guides_run(path):
    run_guide(path)


def test_readme_example_trains_all_three_networks_and_plans_t_a_actions():
    pytest.importorskip("pymunk")
    torch.manual_seed(0)
    scope = run_guide(ROOT / "README.md")
    losses = {"loss_guider", "loss_qvalue", "loss_actor_bc", "loss_actor_q"}
    assert losses <= set(scope["out"].keys())
    loss = scope["loss"]
    for part in ("guider_loss", "critic_loss", "actor_loss"):  # one backward reached every network
        grads = [p.grad for p in getattr(loss, part).parameters() if p.grad is not None]
        assert grads and any(bool(g.abs().sum() > 0) for g in grads), part
    # batch 32; contact_dim 3 (one finger: x, y, flag); T_a = 8 actions of 2-D
    assert scope["plan"]["objective_contact"].shape == (32, 3)
    assert scope["plan"]["action_chunk"].shape == (32, 8, 2)


def test_training_loop_guide_plans_for_its_batch():
    scope = run_guide(ROOT / "docs" / "training_loop.md")
    assert scope["out"]["objective_contact"].shape == (4, 3)
    assert scope["out"]["action_chunk"].shape == (4, 8, 2)  # T_a = 8 of T_p = 16
    assert scope["out"]["action_plan"].shape == (4, 16, 2)


def test_data_guide_batch_has_the_contracts_shapes():
    pytest.importorskip("pymunk")
    scope = run_guide(ROOT / "docs" / "data.md")
    batch = scope["batch"]
    B, T_o, T_p = 256, 2, 16  # the block's batch size and horizons; Push-T: obs 20, act 2
    expected = {"observation": (B, T_o, 20), "objective_contact": (B, 3), "action": (B, T_p, 2),
                ("next", "observation"): (B, T_o, 20), ("next", "objective_contact"): (B, 3),
                ("next", "action"): (B, T_p, 2), ("next", "reward"): (B, 1),
                ("next", "reached"): (B, 1), ("next", "terminated"): (B, 1),
                ("next", "truncated"): (B, 1), ("next", "done"): (B, 1),
                "noised_action": (B, T_p, 2), "noise_level": (B, 1)}
    for key, shape in expected.items():
        assert tuple(batch[key].shape) == shape, key
    # reached is exactly r == R (R = 10 in the block)
    assert torch.equal(batch["next", "reached"], batch["next", "reward"] == 10)


def test_the_collector_snippet_runs():
    """The collector block of docs/training_loop.md with a tiny policy, 20 rollout steps and
    one 16-frame batch: the rollout replans every T_a steps and carries the plan."""
    pytest.importorskip("pymunk")
    from torchrl_hdp import Actor, Guider, HDPPolicy
    from torchrl_hdp.data import Normaliser
    from torchrl_hdp.experts.pusht import PushTExpert

    path = ROOT / "docs" / "training_loop.md"
    (code,) = [c for c, marker in python_blocks(path) if marker and "test_the_collector" in marker]
    for old, new in (("rollout(300,", "rollout(20,"),
                     ("frames_per_batch=300, total_frames=3000",
                      "frames_per_batch=16, total_frames=16")):
        assert old in code
        code = code.replace(old, new)
    torch.manual_seed(0)
    demos = [PushTExpert(seed=0).run_episode(seed=s, max_steps=30) for s in (0, 1)]
    guider = Guider(20, 3, hidden_dims=(16,), num_diffusion_steps=5)
    actor = Actor(20, 2, 3, down_dims=(8, 16))
    scope = {"normaliser": Normaliser(n_fingers=1, contact_obs_dims=[18, 19]).fit(demos),
             "policy": HDPPolicy(guider, actor, T_a=8)}
    exec(compile(code, "docs/training_loop.md", "exec"), scope)
    rollout = scope["rollout"]
    assert rollout.shape[-1] == 20
    replanned = rollout["replanned"].reshape(-1).nonzero().reshape(-1).tolist()
    assert replanned == [0, 8, 16]
    assert rollout["action_plan"].shape[-2:] == (16, 2)
    batch = next(iter(scope["collector"]))
    assert batch.numel() == 16 and "objective_contact" in batch.keys()
    scope["collector"].shutdown()
