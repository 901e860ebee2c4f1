"""Train and evaluate HDP on Tilt (robosuite; paper §VII-A-2), end to end.

    python recipes/tilt.py --preset smoke|cpu|paper [section.key=value ...]

The same pipeline as ``recipes/robomimic.py`` with ``recipes/tilt.yaml``'s defaults:

1. demonstrations: :class:`~torchrl_hdp.experts.tilt.TiltExpert` (push the box to the wall,
   tilt it up, pinch, lift; simulator ground truth), generated where missing and resumable
   (``recipes/robomimic_dataset.py --task tilt``); the box's size changes every episode, so each
   episode keeps its own object-frame point cloud and the replay buffer moves that cloud with
   the box pose;
2. HDP tuples with phased objective contacts (2 fingers), T_o/T_p/T_a/T_r = 2/4/2/2;
3. Guider + Critic, then the Actor against the frozen Critic (``torchrl_hdp.train.Trainer``);
4. success rate over the 50 test seeds (``RobosuiteEnv("tilt")``, a new box size and pose
   each), ``<out_dir>/eval.json`` and 3-D rerun files of a few test episodes.

``model.use_guider=false loss.eta=0`` is the Diffusion Policy baseline; running the same command
again resumes from ``<out_dir>/last.pt``.
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import robomimic  # noqa: E402


def main(argv: list[str] | None = None) -> dict:
    """Run the Tilt recipe (``argv`` as on the command line); returns ``eval.json``'s content."""
    return robomimic.main(argv, config=HERE / "tilt.yaml", doc=__doc__, tasks=("tilt",))


if __name__ == "__main__":
    main()
