"""Steer a trained Push-T policy with prompts, live, in a pygame window.

    python recipes/pusht_prompt.py outputs/pusht_cpu [--seed 100000] [--rrd FILE]

``CKPT_DIR`` is a training run of ``recipes/pusht.py`` (its ``config.yaml`` and ``last.pt``; the
EMA weights are used: :func:`torchrl_hdp.recipe.load_policy`). Left click: queue a prompt (a
cross); right click: clear the queue (the Guider takes over); Space: pause; N: next episode;
Q/Esc: quit. The whole session is recorded to ``CKPT_DIR/rerun/prompt_session.rrd`` (or
``--rrd``); open it with ``rerun FILE``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from torchrl_hdp.recipe import load_policy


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
