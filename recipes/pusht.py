"""Train and evaluate HDP (or Diffusion Policy) on Push-T, end to end.

    python recipes/pusht.py [preset=smoke|cpu|paper] [method=hdp|dp] [section.key=value ...]

1. demonstrations: the scripted Push-T expert's demos in the native format, written where
   missing (resumable; ``python recipes/pusht_dataset.py`` writes them alone);
2. replay buffer of HDP tuples: phased objective contacts labelled on write, min-max
   normalisation on sample, the critic's action noise;
3. Guider + Critic, then the Actor against the frozen Critic (the official order), with EMA
   weights, checkpoints that resume and csv logs;
4. evaluation on the paper's test seeds (max reward per episode): ``<out_dir>/eval.json``, a
   table on stdout, a rendered PNG and rerun recordings.

The config is ``torchrl_hdp/recipe/configs``' base, ``task/pusht.yaml``, ``method/<method>.yaml``
and ``preset/<preset>[/pusht].yaml``; the pipeline is :func:`torchrl_hdp.recipe.run`. Running
the same command again resumes from ``<out_dir>/last.pt``.
"""

from __future__ import annotations

from torchrl_hdp.recipe import main as run_recipe


def main(argv: list[str] | None = None) -> dict:
    """Run the recipe (``argv`` as on the command line); returns ``eval.json``'s content."""
    return run_recipe(argv, task="pusht", tasks=("pusht",), doc=__doc__)


if __name__ == "__main__":
    main()
