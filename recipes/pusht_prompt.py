"""Steer a trained Push-T policy with prompts, live, in a pygame window.

    python recipes/pusht_prompt.py outputs/pusht_cpu_v2 [--seed 100000] [--rrd FILE]

``CKPT_DIR`` is a training run of ``recipes/pusht.py`` (its ``config.yaml`` and ``last.pt``; the
EMA weights are used). Left click: queue a prompt (a cross); right click: clear the queue (the
Guider takes over); Space: pause; N: next episode; Q/Esc: quit. The whole session is recorded
to ``CKPT_DIR/rerun/prompt_session.rrd`` (or ``--rrd``); open it with ``rerun FILE``.
"""

from __future__ import annotations

import argparse
import copy
import sys
from pathlib import Path

from omegaconf import OmegaConf

from torchrl_hdp import HDPPolicy
from torchrl_hdp.data import Normaliser
from torchrl_hdp.eval import EnvPolicy
from torchrl_hdp.objectives.ema import PowerEMA
from torchrl_hdp.train import CheckpointError, check_signature, read_checkpoint

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import signature_of  # noqa: E402
from pusht import make_modules  # noqa: E402


def load_policy(ckpt_dir: str | Path) -> tuple[EnvPolicy, dict]:
    """The trained planner of a ``recipes/pusht.py`` run (EMA weights, env units) and its config.

    Example:
        >>> policy, cfg = load_policy("outputs/pusht_cpu_v2")  # doctest: +SKIP
        >>> cfg["task"]["tau_f"]  # doctest: +SKIP
        7.5
    """
    ckpt_dir = Path(ckpt_dir)
    for name in ("config.yaml", "last.pt"):
        if not (ckpt_dir / name).exists():
            raise SystemExit(f"{ckpt_dir} is not a training run of recipes/pusht.py: no {name} "
                             f"(train one with `python recipes/pusht.py --preset cpu`)")
    cfg = OmegaConf.load(ckpt_dir / "config.yaml")
    try:
        state = read_checkpoint(ckpt_dir / "last.pt")
        # config.yaml must describe the networks in last.pt (the checkpoint's own signature)
        check_signature(state["config"].get("extra", {}), signature_of(cfg), dataset=False)
    except CheckpointError as err:
        raise SystemExit(f"{ckpt_dir / 'last.pt'}: {err}") from None
    guider, actor, _ = make_modules(cfg)
    nets = {"actor": actor, "guider": guider}
    for name, net in nets.items():
        if net is None:
            continue
        ema = PowerEMA(net)
        ema.load_state_dict(state["emas"][name])
        nets[name] = copy.deepcopy(ema.ema).eval()
    t = cfg.task
    normaliser = Normaliser(n_fingers=t.n_fingers, contact_obs_dims=list(t.contact_obs_dims))
    normaliser.load_state_dict(state["normaliser"])
    planner = HDPPolicy(nets["guider"], nets["actor"], T_a=t.T_a, n_fingers=t.n_fingers,
                        round_contacts=cfg.model.get("round_contacts", True))
    return EnvPolicy(planner, normaliser), OmegaConf.to_container(cfg, resolve=True)


def main(argv: list[str] | None = None) -> None:
    """Open the prompt window on a checkpoint (see the module docstring).

    Example:
        >>> main(["outputs/pusht_cpu_v2"])  # doctest: +SKIP
    """
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("ckpt_dir", help="a recipes/pusht.py run (config.yaml + last.pt)")
    parser.add_argument("--seed", type=int, default=100_000, help="first episode's seed")
    parser.add_argument("--rrd", default=None, help="recording (default CKPT_DIR/rerun/...)")
    parser.add_argument("--fps", type=int, default=10)
    parser.add_argument("--max-steps", type=int, default=None)
    args = parser.parse_args(argv)
    from torchrl_hdp.apps.pusht_prompt_window import PushTPromptWindow

    policy, cfg = load_policy(args.ckpt_dir)
    t = cfg["task"]
    rrd = Path(args.rrd) if args.rrd else Path(args.ckpt_dir) / "rerun" / "prompt_session.rrd"
    if policy.planner.guider is None:
        print("note: this checkpoint has no Guider (Diffusion Policy): prompts are drawn but "
              "cannot steer it")
    window = PushTPromptWindow(policy, T_o=t["T_o"], tau_f=t["tau_f"], fps=args.fps,
                               max_steps=args.max_steps or t["max_steps"])
    try:
        window.run(seed=args.seed)
    finally:
        path = window.save(rrd)
        window.close()
        print(f"session recorded to {path} (open it with `rerun {path}`)")


if __name__ == "__main__":
    main()
