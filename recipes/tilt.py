"""Train and evaluate HDP (or Diffusion Policy) on Tilt (robosuite; paper §VII-A-2), end to end.

    python recipes/tilt.py [preset=smoke|cpu|cpu_long|paper] [method=hdp|dp] [section.key=value ...]

1. demonstrations: :class:`~torchrl_hdp.experts.tilt.TiltExpert` (push the box to the wall,
   tilt it up, pinch, lift; simulator ground truth), generated where missing and resumable
   (``recipes/robomimic_dataset.py --task tilt``); the box's size changes every episode, so each
   episode keeps its own object-frame point cloud and the replay buffer moves that cloud with
   the box pose;
2. HDP tuples with phased objective contacts (2 fingers), T_o/T_p/T_a/T_r = 2/4/2/2;
3. Guider + Critic, then the Actor against the frozen Critic;
4. success rate over the 50 test seeds (``RobosuiteEnv("tilt")``, a new box size and pose
   each) and how far each episode got (the box at the wall, its largest tilt, upright:
   :mod:`torchrl_hdp.recipe.tilt`; also in every periodic evaluation),
   ``<out_dir>/eval.json`` and 3-D rerun files of a few test episodes.

``preset=cpu_long`` is Tilt's learning curve on this CPU: 200 demos, 20 000 Actor steps with a
50-seed evaluation every 5 000 (docs/recipes.md).

The config is ``task/tilt.yaml`` over the robosuite tasks' ``task/_robosuite.yaml``; the
pipeline is :func:`torchrl_hdp.recipe.run`. Running the same command again resumes from
``<out_dir>/last.pt``.
"""

from __future__ import annotations

from torchrl_hdp.recipe import main as run_recipe


def main(argv: list[str] | None = None) -> dict:
    """Run the recipe (``argv`` as on the command line); returns ``eval.json``'s content."""
    return run_recipe(argv, task="tilt", tasks=("tilt",), doc=__doc__)


if __name__ == "__main__":
    main()
