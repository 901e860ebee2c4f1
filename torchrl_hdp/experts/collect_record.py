"""What a demonstration records, step by step: :func:`run_demo` runs one scripted episode of a
robosuite task (Lift, Can, Square, Tilt) and :func:`run_movet_demo` one of Move-T, each returning
its per-step arrays (:data:`KEYS`, :data:`TILT_KEYS`, :data:`MOVET_KEYS`) and whether it succeeded.

:mod:`torchrl_hdp.experts.collect` describes the keys and re-exports every name here; the loop
that runs these episodes and writes them is :mod:`torchrl_hdp.experts.collect_loop`.

Example:
    >>> len(KEYS), set(MOVET_KEYS) - set(KEYS) == {"action5", "iou", "stage1_success"}
    (13, True)
"""

from __future__ import annotations

import numpy as np

__all__ = ["KEYS", "MOVET_KEYS", "TILT_KEYS", "run_demo", "run_movet_demo"]

KEYS = ("observation", "eef_pose", "gripper_qpos", "object_pose", "object_state", "fingers",
        "in_contact", "contact_point", "action", "action10", "success", "expert_phase", "seed")
TILT_KEYS = (*KEYS, "object_size")
MOVET_KEYS = (*KEYS, "action5", "iou", "stage1_success")


def run_demo(env, expert, seed: int, max_steps: int) -> tuple[dict, bool]:
    """One demonstrator episode from env seed ``seed``: ``(per-step arrays, success)``.

    The episode stops at the first step whose action makes the task succeed (robomimic's demos
    end there too), or after ``max_steps``; ``expert`` is reset here.

    Example:
        >>> from torchrl_hdp.envs.robosuite_sim import make_robosuite  # doctest: +SKIP
        >>> ep, ok = run_demo(make_robosuite("lift"), make_expert("lift", "proficient", 0),
        ...                   seed=0, max_steps=400)  # doctest: +SKIP
        >>> ok, ep["action10"].shape[1]  # doctest: +SKIP
        (True, 10)
    """
    from torchrl_hdp.envs.robosuite_sim import (
        contact_geom_ids,
        contacts_from_data,
        finger_geom_ids,
        object_body_id,
        object_geom_ids,
        seeded_reset,
    )
    from torchrl_hdp.envs.rotation import matrix_to_quat, robosuite_to_action10

    obs = seeded_reset(env, seed)
    expert.reset(env, seed)
    d = env.sim.data._data
    fingers_g, obj_g = finger_geom_ids(env), object_geom_ids(env)
    touch_g = contact_geom_ids(env)  # the pads; the whole fingers on Tilt
    body, site = object_body_id(env), env.robots[0].eef_site_id["right"]
    sized = hasattr(env, "box_size")  # Tilt: the box's size of this episode, every step
    rows: dict[str, list] = {k: [] for k in (TILT_KEYS if sized else KEYS)}
    success = False
    for _ in range(max_steps):
        flags, points = contacts_from_data(d, touch_g, obj_g)
        fingers = np.stack([d.geom_xpos[g].mean(0) for g in fingers_g])
        eef = np.concatenate([d.site_xpos[site], matrix_to_quat(d.site_xmat[site].reshape(3, 3))])
        w, x, y, z = d.xquat[body]
        rows["observation"].append(np.concatenate([eef, fingers.reshape(-1)]))
        rows["eef_pose"].append(eef)
        rows["gripper_qpos"].append(np.array(obs["robot0_gripper_qpos"]))
        rows["object_pose"].append(np.array([*d.xpos[body], x, y, z, w]))
        rows["object_state"].append(np.array(obs["object-state"]))
        rows["fingers"].append(fingers)
        rows["in_contact"].append(flags.copy())
        rows["contact_point"].append(points.copy())
        if sized:
            rows["object_size"].append(np.array(env.box_size))
        action = expert.act(env)
        rows["action"].append(action)
        rows["action10"].append(robosuite_to_action10(action))
        obs, _, _, _ = env.step(action)
        # TiltExpert: only the pinch's lift counts (not the lip carrying the box in the tilt)
        success = bool(env._check_success()) and getattr(expert, "grasping", True)
        rows["success"].append(success)
        rows["expert_phase"].append(expert.phase[-1])
        rows["seed"].append(seed)
        if success:
            break
    out = {}
    for k, v in rows.items():
        arr = np.asarray(v)
        out[k] = arr.astype(np.float32) if arr.dtype == np.float64 else arr
    return out, success



def run_movet_demo(env, expert, seed: int, max_steps: int) -> tuple[dict, bool]:
    """One Move-T demonstrator episode on a ``MoveTEnv`` (``action_layout="raw"``,
    ``terminate_on_success=False``): ``(per-step arrays, success)``.

    The episode runs until the script is done (the gripper held in the end zone: the stage-2
    objective contact), the T falls off the table, or ``max_steps``; success is stage 2 at the
    last step with the script done. Per step, the env's observation before the action
    (:data:`MOVET_KEYS`), the action as robosuite's 7-D ``action``, the task's 5-D ``action5``
    and the 10-D ``action10`` (:func:`~torchrl_hdp.envs.movet.movet_action_to_action10`), and
    ``success`` (stage 2) after it.

    Example:
        >>> env = _movet_env(800)  # doctest: +SKIP
        >>> ep, ok = run_movet_demo(env, make_expert("movet", "grasp", 0), 3, 800)  # doctest: +SKIP
        >>> ok, ep["action10"].shape[1], ep["expert_phase"][-1]  # doctest: +SKIP
        (True, 10, 10)
    """
    import torch

    from torchrl_hdp.envs.movet_geometry import movet_action_to_action10, robosuite_to_movet_action

    if getattr(env, "action_layout", None) != "raw":
        raise ValueError("run_movet_demo records on MoveTEnv(action_layout='raw'), got "
                         f"{type(env).__name__}")
    td = env.reset(reset_seed=seed)
    expert.reset(env.robosuite_env, seed)
    rows: dict[str, list] = {k: [] for k in MOVET_KEYS}
    for _ in range(max_steps):
        action = expert.act(env.robosuite_env)
        if expert.done:  # the script ran out: the hold is over
            break
        for k in ("observation", "eef_pose", "gripper_qpos", "object_pose", "object_state",
                  "fingers", "in_contact", "contact_point", "iou", "stage1_success"):
            rows[k].append(td[k].numpy().copy())
        a5 = robosuite_to_movet_action(action)
        rows["action"].append(action)
        rows["action5"].append(a5)
        rows["action10"].append(movet_action_to_action10(a5))
        td = env.step(td.set("action", torch.as_tensor(action, dtype=torch.float32)))["next"]
        rows["success"].append(bool(td["success"]))
        rows["expert_phase"].append(expert.phase[-1])
        rows["seed"].append(seed)
        if bool(td["done"]):  # off the table (or max_steps)
            break
    success = bool(rows["success"]) and rows["success"][-1] and expert.done
    out = {}
    for k, v in rows.items():
        arr = np.asarray(v)
        out[k] = arr.astype(np.float32) if arr.dtype == np.float64 else arr
    for k in ("iou", "stage1_success"):
        out[k] = out[k].reshape(-1)
    return out, bool(success)

