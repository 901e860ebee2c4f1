"""How ``in_contact`` is decided, and what the labels of a set of episodes carry.

:func:`distance_contacts` is the authors' distance rule (the alternative to the simulator's
collision flags, :data:`SENSING`); :func:`label_statistics` gives the numbers behind a
contact-sensing choice from the labels of
:func:`~torchrl_hdp.data.contacts.phased_objective_contacts`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from torchrl_hdp.data.poses import _check_finite, _rotations, canonical_pose

if TYPE_CHECKING:  # contacts re-exports this module
    from torchrl_hdp.data.contacts import ContactLabels

__all__ = ["SENSING", "distance_contacts", "label_statistics"]

#: How ``in_contact`` is decided: the simulator's collision flags, or the authors' distance rule
SENSING = ("collision", "distance")


def distance_contacts(
    fingers: np.ndarray,
    object_pose: np.ndarray,
    object_points: np.ndarray,
    *,
    radius: float,
    margin: float,
    quat_order: str = "xyzw",
) -> np.ndarray:
    """The authors' contact rule: a finger touches when within ``radius + margin`` of the object.

    The distance is from the finger's centre to the nearest of ``object_points`` (the object's
    point cloud in its own frame, ``(M, D)``) placed with the pose at each step. With the finger
    radius as ``radius`` this is a gap of at most ``margin`` between the finger's surface and the
    object (the authors: 3 px on Push-T, 1 cm on the robosuite tasks).

    Args:
        fingers: ``(N, F, D)`` finger centres in the world frame.
        object_pose: ``(N, 3)`` SE(2) or ``(N, 7)`` SE(3) poses.
        object_points: ``(M, D)`` points of the object in its frame.
        radius: the finger's radius.
        margin: the largest gap still counted as contact.

    Returns:
        ``(N, F)`` bool.

    Example:
        >>> import numpy as np
        >>> square = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
        >>> fingers = np.array([[[3.0, 0.0]], [[3.6, 0.0]]])   # 2.0 and 2.6 from the nearest point
        >>> pose = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
        >>> distance_contacts(fingers, pose, square, radius=2.0, margin=0.5)[:, 0].tolist()
        [True, False]
    """
    fingers = np.asarray(fingers, dtype=np.float64)
    points = np.asarray(object_points, dtype=np.float64)
    if fingers.ndim != 3:
        raise ValueError(f"'fingers' must be (N, F, D), got shape {fingers.shape}")
    d = fingers.shape[-1]
    if points.ndim != 2 or points.shape[1] != d or len(points) == 0:
        raise ValueError(f"object_points must be (M, {d}) with M > 0, got shape {points.shape}")
    if not (np.isfinite(radius) and np.isfinite(margin) and radius >= 0 and margin >= 0):
        raise ValueError(f"radius and margin must be finite and >= 0, got {radius}, {margin}")
    pose = canonical_pose(np.asarray(object_pose, dtype=np.float64), quat_order)
    if len(pose) != len(fingers):
        raise ValueError(f"{len(fingers)} finger steps but {len(pose)} object poses")
    _check_finite("fingers", fingers)
    rot, trans = _rotations(pose), pose[:, :d]
    # fingers in the object frame, R^T (p - t), then the nearest point of the cloud
    local = np.einsum("nfj,nji->nfi", fingers - trans[:, None, :], rot)
    gap = np.linalg.norm(local[:, :, None, :] - points[None, None], axis=-1).min(axis=-1)
    return gap <= float(radius) + float(margin)


def label_statistics(in_contact: list[np.ndarray], labels: list[ContactLabels]) -> dict:
    """What the labels of a set of episodes carry: the numbers behind a contact-sensing choice.

    * ``contact_fraction``: steps with any finger in contact;
    * ``phases_per_episode``: merged subgoals per episode (Algorithm 3's ``P_I``);
    * ``reward_R_fraction``: tuples with ``r = R``;
    * ``vacuous_R_fraction``: tuples whose objective contact has no finger flagged (nothing to
      reach) and that get ``r = R`` by the vacuous "every flagged finger is within tau_f";
    * ``approach_unflagged_fraction``: of the approach steps (no finger in contact, a contact
      later in the episode), those whose objective contact flags no finger: the Guider is taught
      "no contact" while the demonstrator is on its way to one.

    Example:
        >>> import numpy as np
        >>> from torchrl_hdp.data.contacts import phased_objective_contacts
        >>> lab = phased_objective_contacts(
        ...     np.zeros((4, 1, 2)), np.zeros((4, 1), bool), np.zeros((4, 3)),
        ...     T_r=2, R=10.0, tau_l=1.0, tau_r=0.1, tau_f=1.0)
        >>> label_statistics([np.zeros((4, 1), bool)], [lab])["vacuous_R_fraction"]
        1.0
    """
    if len(in_contact) != len(labels) or not labels:
        raise ValueError(f"need one in_contact array per label set, got {len(in_contact)} and "
                         f"{len(labels)}")
    touch = np.concatenate([np.asarray(c, bool).reshape(len(c), -1).any(1) for c in in_contact])
    reward_r = np.concatenate([lab.done for lab in labels])
    vacuous, approach, approach_unflagged = [], [], []
    for c, lab in zip(in_contact, labels):
        c = np.asarray(c, bool).reshape(len(c), -1)
        n_f = c.shape[1]  # the flags are the last F entries
        none_flagged = lab.objective_contact[:, -n_f:].max(axis=1) < 0.5
        vacuous.append(none_flagged & lab.done)
        touching = c.any(1)
        later = np.append(np.flip(np.maximum.accumulate(np.flip(touching)))[1:], False)
        on_the_way = ~touching & later
        approach.append(on_the_way)
        approach_unflagged.append(on_the_way & none_flagged)
    return {
        "episodes": len(labels),
        "steps": int(touch.size),
        "contact_fraction": float(touch.mean()),
        "phases_per_episode": float(np.mean([len(lab.subgoal_steps) for lab in labels])),
        "reward_R_fraction": float(reward_r.mean()),
        "vacuous_R_fraction": float(np.concatenate(vacuous).mean()),
        "approach_unflagged_fraction": float(np.concatenate(approach_unflagged).sum()
                                             / max(1, np.concatenate(approach).sum())),
    }
