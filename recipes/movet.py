"""Train and evaluate HDP (or Diffusion Policy) on Move-T (simulated; paper §VIII-A), end to end.

    python recipes/movet.py [dataset=push|grasp|both] [method=hdp|dp] [preset=smoke|cpu|paper] \
        [data.imperfect=true] [section.key=value ...]

1. demonstrations: :class:`~torchrl_hdp.experts.movet.MoveTExpert`, one mode per demo (push the
   T with the closed fingers, or grasp and carry it), then the gripper into the end zone, held
   there; recorded on ``MoveTEnv(terminate_on_success=False)``, generated where missing and
   resumable, in ``<data.root>/push`` and ``<data.root>/grasp``. The paper's datasets: push
   128 demos, grasp 64, both = those 192 together;
2. HDP tuples with phased objective contacts (2 fingers) and the final finger positions as the
   stage-2 objective contact (``task.final_contact``), T_o/T_p/T_a/T_r = 2/16/8/8,
   tau_l 0.002 m, tau_r 1 deg, tau_f 0.0075 m; the pre-built T cloud (700 points) moved by the
   T's pose; the Actor predicts the paper's 10-D Pos+6DRot+Close action;
3. Guider + Critic, then the Actor against the frozen Critic (``method=dp``: the Actor alone);
4. evaluation on the 50 test seeds (``MoveTEnv``, 5 Hz, 800 steps), scored at each episode's
   last step: final IoU, stage-1 (IoU > 0.8) and stage-2 (and the gripper in the end zone)
   success rates in ``<out_dir>/eval.json``, and 3-D rerun files of a few test episodes (target,
   end zone, both stages' objective contacts).

The config is ``task/movet.yaml`` over ``task/_robosuite.yaml``; the pipeline is
:func:`torchrl_hdp.recipe.run`. Running the same command again resumes from
``<out_dir>/last.pt``.
"""

from __future__ import annotations

from torchrl_hdp.recipe import main as run_recipe


def main(argv: list[str] | None = None) -> dict:
    """Run the recipe (``argv`` as on the command line); returns ``eval.json``'s content."""
    return run_recipe(argv, task="movet", tasks=("movet",), doc=__doc__)


if __name__ == "__main__":
    main()
