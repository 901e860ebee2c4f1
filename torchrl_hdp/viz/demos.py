"""Demonstration datasets drawn: one robosuite episode as a rerun recording or a PNG timeline.

Both read a folder written by :func:`torchrl_hdp.experts.collect.robosuite_demos` and show its
phased objective contacts before and after Merge (Algorithm 2), the demonstrator's phases and
the misoperations it injected.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from torchrl_hdp._io import atomic_path
from torchrl_hdp.data import load_meta
from torchrl_hdp.experts.collect import CONTACT, PER_EPISODE_POINTS, contact_args
from torchrl_hdp.experts.collect_loop import episode_points_path, read_attempts

__all__ = ["log_episode_rerun", "merge_counts", "plot_episode_contacts"]


def _dataset_task(root: Path) -> tuple[str, dict[int, str]]:
    """A generated folder's task (``meta.json``, read once) and its demonstrator's phase names."""
    from torchrl_hdp.experts import robosuite as rs_experts
    from torchrl_hdp.experts import tilt as tilt_experts

    task = str(load_meta(root).get("task", ""))
    return task, (tilt_experts if task == "tilt" else rs_experts).PHASE_NAMES


def merge_counts(ep, **contact) -> dict:
    """Subgoal counts of one episode before Merge (Algorithm 2's contact changes) and after.

    ``ep`` holds ``fingers``, ``in_contact`` and ``object_pose``. Returns ``recorded``,
    ``merged`` (subgoals kept) and ``removed``.

    Example:
        >>> import numpy as np
        >>> ep = {"fingers": np.zeros((4, 2, 3)), "in_contact": np.zeros((4, 2), bool),
        ...       "object_pose": np.tile([0, 0, 0, 0, 0, 0, 1.0], (4, 1))}
        >>> merge_counts(ep)
        {'recorded': 0, 'merged': 0, 'removed': 0}
    """
    from torchrl_hdp.data.contacts import phased_objective_contacts

    flags = np.asarray(ep["in_contact"]).astype(bool)
    prev = np.vstack([np.zeros((1, flags.shape[1]), bool), flags[:-1]])
    recorded = int((flags != prev).any(axis=1).sum())
    args = dict(CONTACT, **contact)  # the 3-D tasks' thresholds unless given
    lab = phased_objective_contacts(np.asarray(ep["fingers"]), flags, np.asarray(ep["object_pose"]),
                                    **args)
    merged = int(len(lab.subgoal_steps))
    return {"recorded": recorded, "merged": merged, "removed": recorded - merged}


def log_episode_rerun(
    root: str | Path, episode: int, path: str | Path | None = None, *, points: int | None = None
) -> Path:
    """Write one generated episode as a rerun 0.41 ``.rrd`` (atomic) and return its path.

    Entities (``step`` timeline): ``world/object`` (the object pose, a ``Transform3D``) with its
    point cloud ``world/object/points`` (static, object frame),
    ``world/fingers`` (red when touching), ``world/eef`` (grip site; its whole path is the static
    ``world/eef_path``), ``world/contact/recorded``
    (every contact-change subgoal's contact, Algorithm 2), ``world/contact/merged`` (those that
    survive Merge), ``world/contact/objective`` (the objective contact ``C_t``),
    ``metrics/in_contact``, ``metrics/misoperation`` and the text log ``events``. ``points``:
    draw only the first ``points`` of the object's cloud (a smaller file).

    Example:
        >>> log_episode_rerun("outputs/data/lift_mh", 0).name  # doctest: +SKIP
        'episode_000000.rrd'
    """
    import rerun as rr
    from tensordict import TensorDict

    from torchrl_hdp.data.contacts import phased_objective_contacts

    root = Path(root)
    saved = TensorDict.load_memmap(str(root / "episodes" / f"episode_{episode:06d}"))
    td = {k: v.numpy() for k, v in saved.items()}
    rec_info = read_attempts(root).get(episode, {})
    task, phase_names = _dataset_task(root)
    per_episode = task in PER_EPISODE_POINTS
    pts_file = episode_points_path(root, episode) if per_episode else root / "object_points.npy"
    pts = np.load(pts_file)[:points]
    flags = td["in_contact"].astype(bool)
    lab = phased_objective_contacts(td["fingers"], flags, td["object_pose"],
                                    **contact_args(task))
    prev = np.vstack([np.zeros((1, 2), bool), flags[:-1]])
    recorded = np.flatnonzero((flags != prev).any(axis=1))
    kept = set(int(s) for s in lab.subgoal_steps)
    out = Path(path) if path is not None else root / f"episode_{episode:06d}.rrd"
    with atomic_path(out, suffix=".rrd") as tmp:  # a reader never sees a half-written file
        stream = rr.RecordingStream("torchrl_hdp_robomimic_dataset")
        stream.save(str(tmp))
        misop = np.zeros(len(flags))
        events: dict[int, list[str]] = {}
        phases = td["expert_phase"]
        for t in range(len(flags)):
            if t == 0 or phases[t] != phases[t - 1]:
                events.setdefault(t, []).append(f"phase: {phase_names[int(phases[t])]}")
        for kind, a, b in rec_info.get("misoperations", []):
            b = len(flags) - 1 if b < 0 else b
            if kind != "overshoot":
                misop[a : b + 1] = 1.0
            events.setdefault(a, []).append(f"misoperation {kind}: steps {a}-{b}")
        for s in recorded:
            state = "kept by Merge" if int(s) in kept else "REMOVED by Merge"
            events.setdefault(int(s), []).append(
                f"contact change at step {s}: {flags[s].tolist()} ({state})")
        eef = td["eef_pose"][:, :3]
        stream.log("world/eef_path", rr.LineStrips3D([eef], radii=0.001), static=True)
        # the cloud is logged once in the object frame; the object's pose moves it every step
        stream.log("world/object/points", rr.Points3D(pts, radii=0.002, colors=[180, 180, 200]),
                   static=True)
        for t in range(len(flags)):
            stream.set_time("step", sequence=t)
            pose = td["object_pose"][t]
            stream.log("world/object", rr.Transform3D(translation=pose[:3],
                                                      quaternion=rr.Quaternion(xyzw=pose[3:7])))
            col = [[220, 40, 40] if f else [40, 120, 220] for f in flags[t]]
            stream.log("world/fingers", rr.Points3D(td["fingers"][t], radii=0.008, colors=col))
            stream.log("world/eef", rr.Points3D(eef[t : t + 1], radii=0.004,
                                                 colors=[250, 250, 250]))
            c = lab.objective_contact[t]
            on = c[6:8] > 0.5
            stream.log("world/contact/objective",
                       rr.Points3D(c[:6].reshape(2, 3)[on], radii=0.006, colors=[40, 200, 60]))
            past = recorded[recorded <= t]
            for name, sel in (("recorded", past), ("merged", [s for s in past if int(s) in kept])):
                p = [td["fingers"][s][flags[s]] for s in sel]
                p = np.concatenate(p) if p and any(len(x) for x in p) else np.zeros((0, 3))
                stream.log(f"world/contact/{name}", rr.Points3D(p, radii=0.004,
                           colors=[250, 150, 0] if name == "recorded" else [0, 200, 200]))
            stream.log("metrics/in_contact", rr.Scalars(float(flags[t].sum())))
            stream.log("metrics/misoperation", rr.Scalars(misop[t]))
            stream.log("metrics/phase", rr.Scalars(float(td["expert_phase"][t])))
            if t in events:
                stream.log("events", rr.TextLog("; ".join(events[t])))
        stream.flush()
        stream.disconnect()
    return out


def plot_episode_contacts(root: str | Path, episode: int, path: str | Path) -> Path:
    """PNG timeline of one episode: finger contact flags, the injected misoperations (shaded),
    the recorded contact changes (red x: removed by Merge, green o: kept) and how far the object
    has moved from its initial pose.

    Example:
        >>> plot_episode_contacts("outputs/data/lift_mh", 0, "ep0.png").suffix  # doctest: +SKIP
        '.png'
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from tensordict import TensorDict

    from torchrl_hdp.data.contacts import phased_objective_contacts

    root = Path(root)
    td = TensorDict.load_memmap(str(root / "episodes" / f"episode_{episode:06d}"))
    flags = td["in_contact"].numpy().astype(bool)
    pose = td["object_pose"].numpy()
    task, phase_names = _dataset_task(root)
    lab = phased_objective_contacts(td["fingers"].numpy(), flags, pose, **contact_args(task))
    prev = np.vstack([np.zeros((1, 2), bool), flags[:-1]])
    recorded = np.flatnonzero((flags != prev).any(axis=1))
    kept = np.isin(recorded, lab.subgoal_steps)
    fig = Figure(figsize=(9, 3.2))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(111)
    colours = {"touch": "tab:orange", "failed_grasp": "tab:purple", "overshoot": "tab:gray"}
    for kind, a, b in read_attempts(root).get(episode, {}).get("misoperations", []):
        b = len(flags) - 1 if b < 0 else b
        ax.axvspan(a, b, color=colours.get(kind, "tab:gray"), alpha=0.15, label=kind)
    steps = np.arange(len(flags))
    part = "finger" if task == "tilt" else "pad"  # Tilt counts the whole fingers' contacts
    ax.step(steps, flags[:, 0] + 0.02, where="post", label=f"left {part} in contact")
    ax.step(steps, flags[:, 1] * 0.96, where="post", label=f"right {part} in contact")
    if "expert_phase" in td.keys():  # the demonstrator's phases, named at their first step
        phase = td["expert_phase"].numpy()
        for t in np.flatnonzero(np.r_[True, phase[1:] != phase[:-1]]):
            ax.axvline(t, color="0.7", lw=0.6, ls="--")
            ax.text(t + 0.5, -0.04, phase_names[int(phase[t])], fontsize=6, rotation=90,
                    va="bottom", color="0.35")
    moved = np.linalg.norm(pose[:, :3] - pose[0, :3], axis=1)
    ax.plot(steps, np.clip(moved / 0.1, 0, 1.2), "k:", label="object moved (/10 cm)")
    ax.plot(recorded[~kept], np.full((~kept).sum(), 1.1), "rx", ms=8, label="removed by Merge")
    ax.plot(recorded[kept], np.full(kept.sum(), 1.1), "go", ms=7, label="kept by Merge")
    ax.set_xlabel("step")
    ax.set_ylim(-0.05, 1.25)
    ax.set_title(f"{root.name} episode {episode}: phased-contact Merge")
    ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=7)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    return out
