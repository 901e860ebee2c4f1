"""HDPPolicy in a real TorchRL rollout on Push-T, and the paper-size modules."""

import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_hdp import Actor, Critic, Guider, HDPPolicy

pytest.importorskip("pymunk")
from torchrl_hdp.envs.history import observation_history  # noqa: E402
from torchrl_hdp.envs.pusht import PushTEnv  # noqa: E402


def test_multistep_rollout_executes_t_a_actions_per_plan():
    torch.manual_seed(0)
    T_o, T_p, T_a = 2, 16, 8
    env = TransformedEnv(PushTEnv(), observation_history(T_o))
    env.set_seed(0)
    guider = Guider(20, 3, T_o, hidden_dims=(32,), num_diffusion_steps=5)
    actor = Actor(20, 2, 3, T_o, T_p, down_dims=(16, 32))
    planner = HDPPolicy(guider, actor, T_a=T_a)
    chunks = []
    planner.register_forward_hook(lambda m, args, out: chunks.append(out["action_chunk"].clone()))
    with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
        # an untrained planner: no normaliser to speak of
        rollout = env.rollout(20, planner.multistep(require_normalised=False),
                              break_when_any_done=False)
    assert rollout["observation"].shape == (20, T_o, 20)
    # 20 steps with T_a = 8: plans at steps 0, 8 and 16
    assert len(chunks) == 3
    executed = torch.cat(chunks).reshape(-1, 2)[:20]
    torch.testing.assert_close(rollout["action"], executed)


@pytest.mark.parametrize(
    "name, make, paper",
    [
        ("actor", lambda: Actor(13, 10, 8, 2, 16, point_cloud=True), 9.5e6),
        ("guider", lambda: Guider(13, 8, 2, point_cloud=True), 1.2e6),
        ("critic x2", lambda: torch.nn.ModuleList(
            [Critic(13, 10, 8, 2, 8, point_cloud=True) for _ in range(2)]), 0.8e6),
    ],
)
def test_paper_size_parameter_counts(name, make, paper):
    # appendix "Hyperparameters for Networks", 3-D task (13-D proprio, 10-D actions,
    # 8-D contact, 1024-point cloud): within ±15 %
    n = sum(p.numel() for p in make().parameters())
    assert abs(n - paper) / paper < 0.15, f"{name}: {n / 1e6:.2f} M vs paper {paper / 1e6} M"
