"""Data: phased objective contacts, replay-buffer transforms, HDP tuples, normaliser, I/O.

>>> from torchrl_hdp.data import PhasedContacts, ActionNoise, make_replay_buffer
"""

from .contacts import ContactLabels, phased_objective_contacts, pose_distance, pose_similarity
from .replay_buffer import HDPWindows, HDPWindowSampler, make_replay_buffer
from .transforms import ActionNoise, PhasedContacts, label_episode

__all__ = [
    "ActionNoise",
    "ContactLabels",
    "HDPWindowSampler",
    "HDPWindows",
    "PhasedContacts",
    "label_episode",
    "make_replay_buffer",
    "phased_objective_contacts",
    "pose_distance",
    "pose_similarity",
]
