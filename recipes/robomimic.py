"""Train and evaluate HDP (or Diffusion Policy) on the robomimic tasks (robosuite Lift / Can /
Square), end to end.

    python recipes/robomimic.py [task=lift|can|square] [dataset=ph|mh] [method=hdp|dp] \
        [preset=smoke|cpu|paper] [model.point_encoder=none|pointnet_hdp|pointnet2|...] \
        [section.key=value ...]

1. demonstrations: the scripted robosuite demonstrators (``ph`` = proficient, ``mh`` =
   multi-human style), generated where missing (resumable; ``recipes/robomimic_dataset.py``
   writes them alone), or a real robomimic HDF5 file converted by
   ``recipes/robomimic_import.py`` (``data.root=<folder>``);
2. replay buffer of HDP tuples: phased objective contacts (2 fingers, SE(3) object poses)
   labelled on write; min-max normalisation and the object point cloud of each frame (the
   stored object-frame cloud moved with the object pose) on sample;
3. Guider + Critic, then the Actor against the frozen Critic, with EMA weights, checkpoints
   that resume and csv logs;
4. evaluation: success rate over the 50 test seeds (``RobosuiteEnv`` in a ``SerialEnv``),
   ``<out_dir>/eval.json``, a table on stdout and 3-D rerun files of a few test episodes.

``model.point_encoder`` is the paper's 3-D encoder comparison (``none`` conditions on the
object's low-dim state instead of a point cloud). The task defaults to ``can``; the pipeline is
:func:`torchrl_hdp.recipe.run`. Running the same command again resumes from
``<out_dir>/last.pt``.
"""

from __future__ import annotations

from torchrl_hdp.recipe import main as run_recipe


def main(argv: list[str] | None = None) -> dict:
    """Run the recipe (``argv`` as on the command line); returns ``eval.json``'s content."""
    return run_recipe(argv, task="can", tasks=("lift", "can", "square"), doc=__doc__)


if __name__ == "__main__":
    main()
