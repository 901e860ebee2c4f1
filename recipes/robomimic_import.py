"""Turn a robomimic HDF5 file (``low_dim.hdf5``, ``*_abs.hdf5``, ...) into an HDP dataset.

    python recipes/robomimic_import.py PATH.hdf5 --out outputs/data/can_ph_robomimic \
        [--task can] [--absolute | --delta] [--mode proficient|multi_human] [--n 200]
    python recipes/robomimic.py task=can dataset=ph data.root=outputs/data/can_ph_robomimic

Every stored MuJoCo state is set in robosuite and read back: fingertip pads, per-finger contacts
and contact points, the object pose, the 13-D proprioception; delta actions become the absolute
world-frame targets robosuite's OSC_POSE aims at
(:mod:`torchrl_hdp.apps.robomimic_convert`). The task and the action type come from the file's
``env_args`` unless given. Resumable: demos already written are skipped.
"""

from __future__ import annotations

import argparse

from torchrl_hdp.apps.robomimic_convert import convert_robomimic_hdf5


def main(argv: list[str] | None = None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("path", help="robomimic HDF5 file (data/demo_i/{states, actions, obs})")
    p.add_argument("--out", required=True, help="folder of the HDP dataset to write")
    p.add_argument("--task", choices=["lift", "can", "square"], default=None)
    kind = p.add_mutually_exclusive_group()
    kind.add_argument("--absolute", dest="absolute", action="store_true", default=None)
    kind.add_argument("--delta", dest="absolute", action="store_false")
    p.add_argument("--mode", choices=["proficient", "multi_human"], default="proficient",
                   help="ph files: proficient, mh files: multi_human (the recipe's dataset=)")
    p.add_argument("--n", type=int, default=None, help="only the first N demos")
    p.add_argument("--points", type=int, default=1024, help="object points stored")
    a = p.parse_args(argv)
    return convert_robomimic_hdf5(a.path, a.out, task=a.task, absolute=a.absolute, mode=a.mode,
                                  n_demos=a.n, n_points=a.points)


if __name__ == "__main__":
    main()
