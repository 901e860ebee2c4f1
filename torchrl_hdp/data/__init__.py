"""Data: phased objective contacts, replay-buffer transforms, HDP tuples, normaliser, I/O.

>>> from torchrl_hdp.data import PhasedContacts, ActionNoise, make_replay_buffer
"""

from .contacts import ContactLabels, phased_objective_contacts, pose_distance, pose_similarity
from .episodes import load_dataset, load_meta, pad_episode, write_episode, write_meta
from .exporters import PUSHT_ZARR_KEYS, export_diffusion_policy_zarr
from .importers import (
    from_lerobot,
    import_diffusion_policy_zarr,
    import_robomimic_hdf5,
    pusht_observation,
    robomimic_demo_names,
)
from .normaliser import Normaliser
from .replay_buffer import HDPWindows, HDPWindowSampler, make_replay_buffer
from .transforms import ActionNoise, ObjectPointCloud, PhasedContacts, label_episode

__all__ = [
    "PUSHT_ZARR_KEYS",
    "export_diffusion_policy_zarr",
    "ActionNoise",
    "ContactLabels",
    "HDPWindowSampler",
    "HDPWindows",
    "Normaliser",
    "ObjectPointCloud",
    "PhasedContacts",
    "from_lerobot",
    "import_diffusion_policy_zarr",
    "import_robomimic_hdf5",
    "label_episode",
    "load_dataset",
    "load_meta",
    "make_replay_buffer",
    "pad_episode",
    "phased_objective_contacts",
    "pose_distance",
    "pose_similarity",
    "pusht_observation",
    "robomimic_demo_names",
    "write_episode",
    "write_meta",
]
