"""robosuite env: finger contacts in a scripted grasp, rigid point clouds, specs, seeds, batching.

The expectations are computed here from MuJoCo's own data (contact list by geom *name*, geom
poses ``geom_xpos``/``geom_xmat``, geom sizes and mesh triangles), not through the env's helpers.
"""

from __future__ import annotations

import doctest
import functools

import numpy as np
import pytest
import torch

pytest.importorskip("robosuite")
mujoco = pytest.importorskip("mujoco")

from torchrl.envs import ParallelEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from torchrl_hdp.envs import robosuite as robosuite_env  # noqa: E402
from torchrl_hdp.envs.robosuite import RobosuiteEnv  # noqa: E402
from torchrl_hdp.envs.robosuite_sim import make_robosuite, seeded_reset  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning", "ignore::DeprecationWarning")

OBJECT_GEOM = {"lift": "cube_g0", "can": "Can_g0", "square": "SquareNut_g"}
PADS = ("gripper0_right_finger1_pad_collision", "gripper0_right_finger2_pad_collision")


@functools.cache
def _lift() -> RobosuiteEnv:
    return RobosuiteEnv("lift", seed=0, n_points=512)


def _mj(env: RobosuiteEnv):
    return env.robosuite_env.sim.model._model, env.robosuite_env.sim.data._data


def _contacts_by_name(env: RobosuiteEnv, obj_prefix: str) -> list[bool]:
    """Per pad: is there a (pad, object geom) pair in MuJoCo's contact list? Names only."""
    m, d = _mj(env)
    out = []
    for pad in PADS:
        hit = False
        for c in d.contact[: d.ncon] if d.ncon else []:
            names = {m.geom(int(c.geom1)).name, m.geom(int(c.geom2)).name}
            if pad in names and any(n.startswith(obj_prefix) and n != pad for n in names):
                hit = True
        out.append(hit)
    return out


def _act(pos, quat_xyzw, grip: float) -> torch.Tensor:
    m = np.asarray(_quat_matrix(quat_xyzw))
    return torch.tensor([*pos, *m[:, 0], *m[:, 1], grip], dtype=torch.float32)


def _quat_matrix(q) -> np.ndarray:
    """Hand-written xyzw -> matrix (independent of the module under test)."""
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


def _box_surface_error(points: np.ndarray, xpos, xmat, size) -> np.ndarray:
    """Per point: distance from the surface of a box geom (0 on a face), in the geom frame."""
    local = (points - xpos) @ np.asarray(xmat).reshape(3, 3)  # R^T (p - x)
    excess = np.abs(local) - size  # <= 0 inside, one coordinate = 0 on a face
    outside = np.linalg.norm(np.maximum(excess, 0.0), axis=1)
    inside = np.where((excess <= 0).all(1), -excess.max(1), 0.0)
    return outside + inside


def _grasp(env: RobosuiteEnv, seed: int):
    """Scripted top grasp and lift from ground truth; yields (phase, td) after each step."""
    td = env.reset(reset_seed=seed)
    quat = td["eef_pose"][3:].double().numpy()
    obj = td["object_pose"][:3].double().numpy()
    plan = [("above", obj + [0, 0, 0.10], -1.0, 25), ("down", obj, -1.0, 25),
            ("close", obj, 1.0, 15), ("lift", obj + [0, 0, 0.15], 1.0, 20)]  # fmt: skip
    for phase, pos, grip, n in plan:
        for _ in range(n):
            td["action"] = _act(pos, quat, grip)
            td = env.step(td)["next"]
            yield phase, td


def test_contact_flags_follow_mujoco_contact_list_in_scripted_grasp():
    env = _lift()
    m, d = _mj(env)
    cube = m.geom("cube_g0").id
    seen = {"above": [], "down": [], "close": [], "lift": []}
    for phase, td in _grasp(env, seed=1):
        flags = td["in_contact"].tolist()
        assert flags == _contacts_by_name(env, "cube_g0"), phase
        seen[phase].append(flags)
        # fingers are the pad geoms' centres
        for i, pad in enumerate(PADS):
            np.testing.assert_allclose(td["fingers"][i].numpy(), d.geom_xpos[m.geom(pad).id],
                                       atol=1e-6)  # fmt: skip
        cp = td["contact_point"].double().numpy()
        for i in range(2):
            if flags[i]:  # the contact point lies on the cube's surface (up to penetration)
                err = _box_surface_error(cp[i : i + 1], d.geom_xpos[cube], d.geom_xmat[cube],
                                         m.geom_size[cube])  # fmt: skip
                assert err[0] < 2e-3
            else:
                assert (cp[i] == 0).all()
    # open gripper around the cube: no touch before closing; both pads touch once closed
    assert not any(any(f) for f in seen["above"] + seen["down"])
    assert all(f == [True, True] for f in seen["close"][-5:])
    assert all(f == [True, True] for f in seen["lift"])
    assert td["success"].item()  # lifted


def test_contact_flags_false_for_a_non_pad_touch():
    """Pressing the closed fingers' outer side onto the table gives no object contact."""
    env = _lift()
    td = env.reset(reset_seed=2)
    quat = td["eef_pose"][3:].double().numpy()
    obj = td["object_pose"][:3].double().numpy()
    away = obj + np.array([0.0, 0.15, -0.01])
    for _ in range(30):
        td["action"] = _act(away, quat, 1.0)
        td = env.step(td)["next"]
        assert td["in_contact"].tolist() == [False, False]
    m, d = _mj(env)
    names = {m.geom(int(c.geom1)).name for c in d.contact[: d.ncon]} | {
        m.geom(int(c.geom2)).name for c in d.contact[: d.ncon]
    }
    assert any("finger" in n for n in names)  # the fingers do touch something: the table


def test_tilt_contacts_count_the_whole_fingers():
    """Tilt is pushed and tilted with the closed fingers' sides: ``in_contact`` counts any
    finger geom (by name in MuJoCo's contact list), while ``fingers`` stay the pad centres."""
    from torchrl_hdp.envs.rotation import robosuite_to_action10
    from torchrl_hdp.experts.tilt import TiltExpert

    env = RobosuiteEnv("tilt", seed=0, point_cloud=False)
    td = env.reset(reset_seed=3)
    expert = TiltExpert()
    expert.reset(env.robosuite_env, 3)
    m, d = _mj(env)
    touched = 0
    for _ in range(90):  # approach, descend, push to the wall
        td["action"] = torch.as_tensor(robosuite_to_action10(expert.act(env.robosuite_env)),
                                       dtype=torch.float32)
        td = env.step(td)["next"]
        want = []
        for side in ("finger1", "finger2"):
            hit = False
            for c in d.contact[: d.ncon] if d.ncon else []:
                names = {m.geom(int(c.geom1)).name, m.geom(int(c.geom2)).name}
                if any(side in n for n in names) and any(n.startswith("box") for n in names):
                    hit = True
            want.append(hit)
        assert td["in_contact"].tolist() == want
        touched += any(want)
        for i, pad in enumerate(PADS):
            np.testing.assert_allclose(td["fingers"][i].numpy(), d.geom_xpos[m.geom(pad).id],
                                       atol=1e-6)  # fmt: skip
    assert touched > 10  # the push is a long finger contact
    env.close()


def test_point_cloud_moves_rigidly_with_the_cube():
    env = _lift()
    m, d = _mj(env)
    g = m.geom("cube_g0").id
    start = None
    for phase, td in _grasp(env, seed=3):
        if start is None:
            start = td["object_pose"].clone()
        if phase in ("close", "lift"):
            pc = td["point_cloud"].double().numpy()
            err = _box_surface_error(pc, d.geom_xpos[g], d.geom_xmat[g], m.geom_size[g])
            assert err.max() < 1e-6, (phase, err.max())
    moved = (td["object_pose"][:3] - start[:3]).norm().item()
    assert moved > 0.1
    # every face of the cube gets points, in proportion to its area (all 6 faces of a near-cube)
    local = (td["point_cloud"].double().numpy() - d.geom_xpos[g]) @ d.geom_xmat[g].reshape(3, 3)
    face = np.argmax(np.abs(local) / m.geom_size[g], 1) * 2 + (local[np.arange(len(local)),
                     np.argmax(np.abs(local) / m.geom_size[g], 1)] > 0)  # fmt: skip
    counts = np.bincount(face, minlength=6)
    assert counts.min() > 0.5 * len(local) / 6 * 0.5


def _teleport(env: RobosuiteEnv, pos, quat_xyzw) -> None:
    """Put the object's free joint at a pose (velocities zero) and recompute positions."""
    m, d = _mj(env)
    body = m.body(env._ep.obj_body)
    jnt = m.body_jntadr[body.id]
    adr = m.jnt_qposadr[jnt]
    x, y, z, w = quat_xyzw
    d.qpos[adr : adr + 7] = [*pos, w, x, y, z]
    d.qvel[m.jnt_dofadr[jnt] : m.jnt_dofadr[jnt] + 6] = 0
    mujoco.mj_forward(m, d)


def _mesh_surface_error(points_local: np.ndarray, m, geom: int) -> np.ndarray:
    """Per point (geom frame): distance to the nearest triangle of the geom's mesh."""
    mid = m.geom_dataid[geom]
    v0, nv = m.mesh_vertadr[mid], m.mesh_vertnum[mid]
    f0, nf = m.mesh_faceadr[mid], m.mesh_facenum[mid]
    tri = m.mesh_vert[v0 : v0 + nv][m.mesh_face[f0 : f0 + nf]].astype(np.float64)
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    best = np.full(len(points_local), np.inf)
    for k in range(0, len(points_local), 64):
        p = points_local[k : k + 64, None, :]  # (P, 1, 3)
        dist = np.abs(((p - a) * n).sum(-1))  # plane distance (P, F)
        q = p - dist[..., None] * np.sign(((p - a) * n).sum(-1))[..., None] * n
        # barycentric coordinates of the projection
        v0_, v1_, v2_ = b - a, c - a, q - a
        d00, d01, d11 = (v0_ * v0_).sum(-1), (v0_ * v1_).sum(-1), (v1_ * v1_).sum(-1)
        d20, d21 = (v2_ * v0_).sum(-1), (v2_ * v1_).sum(-1)
        den = d00 * d11 - d01 * d01
        v = (d11 * d20 - d01 * d21) / den
        w = (d00 * d21 - d01 * d20) / den
        inside = (v >= -1e-9) & (w >= -1e-9) & (v + w <= 1 + 1e-9)
        best[k : k + 64] = np.where(inside, dist, np.inf).min(1)
    return best


@pytest.mark.parametrize("task", ["can", "square"])
def test_point_cloud_on_object_geoms_after_a_teleport_and_a_step(task):
    env = RobosuiteEnv(task, seed=0, n_points=256)
    td = env.reset()
    m, d = _mj(env)
    rot = np.random.default_rng(0).normal(size=4)
    rot /= np.linalg.norm(rot)
    _teleport(env, td["object_pose"][:3].double().numpy() + [0.02, -0.03, 0.15], rot)
    hold = _act(td["eef_pose"][:3].double().numpy(), td["eef_pose"][3:].double().numpy(), -1)
    for _ in range(3):  # the object falls and tumbles
        td["action"] = hold
        td = env.step(td)["next"]
    pc = td["point_cloud"].double().numpy()
    geoms = [g for g in range(m.ngeom) if m.geom(g).name.startswith(OBJECT_GEOM[task])
             and m.geom_contype[g]]  # fmt: skip
    errs = []
    for g in geoms:
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            errs.append(_box_surface_error(pc, d.geom_xpos[g], d.geom_xmat[g], m.geom_size[g]))
        else:
            assert m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH
            local = (pc - d.geom_xpos[g]) @ d.geom_xmat[g].reshape(3, 3)
            errs.append(_mesh_surface_error(local, m, g))
    err = np.min(errs, axis=0)
    assert err.max() < 1e-6, err.max()
    # only the outer surface: no point hides strictly inside another of the object's boxes
    for g in geoms:
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            local = (pc - d.geom_xpos[g]) @ d.geom_xmat[g].reshape(3, 3)
            assert not (np.abs(local) < m.geom_size[g] - 1e-5).all(1).any()
    # the pose the env reports is the root body's, as MuJoCo has it
    b = env._ep.obj_body
    np.testing.assert_allclose(td["object_pose"][:3].numpy(), d.xpos[b], atol=1e-6)
    w, x, y, z = d.xquat[b]
    q = td["object_pose"][3:].double().numpy()
    assert abs(abs(q @ np.array([x, y, z, w])) - 1) < 1e-6


@pytest.mark.parametrize("task", ["lift", "can", "square"])
def test_check_env_specs(task):
    env = _lift() if task == "lift" else RobosuiteEnv(task, seed=0, n_points=64)
    check_env_specs(env)
    td = env.reset()
    assert td["observation"].shape == (13,)
    np.testing.assert_allclose(td["observation"][:7].numpy(), td["eef_pose"].numpy())
    np.testing.assert_allclose(td["observation"][7:].numpy(), td["fingers"].reshape(-1).numpy())


@pytest.mark.parametrize("kwargs", [{"raw_action": True}, {"absolute": False}])
def test_check_env_specs_other_action_modes(kwargs):
    env = RobosuiteEnv("lift", seed=0, point_cloud=False, **kwargs)
    check_env_specs(env)
    assert env.action_spec.shape == ((7,) if kwargs.get("raw_action") else (10,))


def test_10d_and_raw_actions_drive_the_same_motion():
    env10 = _lift()
    env7 = RobosuiteEnv("lift", seed=0, point_cloud=False, raw_action=True)
    t10, t7 = env10.reset(reset_seed=5), env7.reset(reset_seed=5)
    torch.testing.assert_close(t10["observation"], t7["observation"])
    from scipy.spatial.transform import Rotation

    q = t10["eef_pose"][3:].double().numpy()
    target = Rotation.from_rotvec([0.0, 0.0, 0.3]) * Rotation.from_quat(q)
    pos = t10["eef_pose"][:3].double().numpy() + [0.03, 0.0, -0.02]
    t10["action"] = _act(pos, target.as_quat(), -1.0)
    t7["action"] = torch.tensor([*pos, *target.as_rotvec(), -1.0], dtype=torch.float32)
    a10, a7 = t10["action"], t7["action"]
    for _ in range(10):
        t10 = env10.step(t10.set("action", a10))["next"]
        t7 = env7.step(t7.set("action", a7))["next"]
    torch.testing.assert_close(t10["observation"], t7["observation"], atol=1e-5, rtol=0)
    # absolute control reached the commanded pose
    np.testing.assert_allclose(t10["eef_pose"][:3].numpy(), pos, atol=5e-3)
    reached = Rotation.from_quat(t10["eef_pose"][3:].double().numpy())
    assert (reached * target.inv()).magnitude() < 0.05


def test_seeds_reproduce_the_initial_placement():
    a = RobosuiteEnv("can", seed=7, n_points=32)
    b = RobosuiteEnv("can", seed=7, n_points=32)
    ta, tb = a.reset(), b.reset()
    for key in ("object_pose", "observation", "point_cloud", "object_state"):
        torch.testing.assert_close(ta[key], tb[key], atol=0, rtol=0)
    # next resets follow the seed sequence, and another seed gives another placement
    t2 = a.reset()
    assert (t2["object_pose"] - ta["object_pose"]).abs().max() > 1e-3
    t2b = b.reset(reset_seed=8)
    torch.testing.assert_close(t2["object_pose"], t2b["object_pose"], atol=0, rtol=0)
    # set_seed goes back; the same actions replay the same trajectory
    a.set_seed(7)
    b.set_seed(7)
    ra = a.rollout(5, break_when_any_done=False, policy=lambda td: td.set("action", _hold(td)))
    rb = b.rollout(5, break_when_any_done=False, policy=lambda td: td.set("action", _hold(td)))
    torch.testing.assert_close(ra["next", "observation"], rb["next", "observation"], atol=0, rtol=0)
    torch.testing.assert_close(ra["object_pose"][0], ta["object_pose"], atol=0, rtol=0)
    # the numpy global generator is left as it was
    np.random.seed(123)
    expected = np.random.rand()
    np.random.seed(123)
    a.reset()
    assert np.random.rand() == expected


@pytest.mark.parametrize("task", ["can", "square"])
def test_reset_object_state_holds_the_object_position(task):
    """robosuite's own reset dict has a zero object-state for Can/Square; ours is filled."""
    td = RobosuiteEnv(task, seed=3, point_cloud=False).reset()
    state, pos = td["object_state"].numpy(), td["object_pose"][:3].numpy()
    eef = td["eef_pose"][:3].numpy()
    # robosuite 1.5.1 orders it [object in the gripper frame: pos, quat | object pos, quat]
    np.testing.assert_allclose(state[7:10], pos, atol=1e-6)
    # the relative position is expressed in robosuite's gripper frame: compare its length
    assert abs(np.linalg.norm(state[:3]) - np.linalg.norm(pos - eef)) < 1e-5
    assert abs(np.linalg.norm(state[3:7]) - 1.0) < 1e-5  # a unit quaternion, not zeros


def _hold(td) -> torch.Tensor:
    pose = td["eef_pose"].double().numpy()
    return _act(pose[:3] + [0.0, 0.0, -0.01], pose[3:], 1.0)


def test_parallel_env_two_workers():
    make = functools.partial(RobosuiteEnv, "lift", n_points=16)
    penv = ParallelEnv(2, make, mp_start_method="fork")
    try:
        penv.set_seed(11)
        td = penv.rollout(3, break_when_any_done=False)
        assert td.shape == (2, 3)
        assert td["next", "point_cloud"].shape == (2, 3, 16, 3)
        assert td["next", "in_contact"].dtype == torch.bool
        # workers got different seeds, so different placements
        assert (td["object_pose"][0, 0] - td["object_pose"][1, 0]).abs().max() > 1e-4
    finally:
        penv.close()


@pytest.mark.parametrize(
    "kwargs, match",
    [({"robot": "Sawyer"}, r"'Sawyer'.*\['Panda'\]"),
     ({"controller": "JOINT_POSITION"}, r"'JOINT_POSITION'.*\['OSC_POSE'\]"),
     ({"task": "stack"}, r"'stack'.*\['can', 'lift', 'square'\]")],  # fmt: skip
)
def test_unsupported_robot_controller_task_raise(kwargs, match):
    kwargs = {"task": "lift", **kwargs}
    with pytest.raises(ValueError, match=match):
        RobosuiteEnv(**kwargs)
    with pytest.raises(ValueError, match=match):
        make_robosuite(**kwargs)


def test_bad_actions_raise():
    env = _lift()
    td = env.reset()
    td["action"] = torch.full((10,), float("nan"))
    with pytest.raises(ValueError, match="finite"):
        env.step(td)
    td["action"] = torch.zeros(7)
    with pytest.raises(ValueError, match="10 entries"):
        env.step(td)


def test_truncation_after_max_steps():
    env = RobosuiteEnv("lift", seed=0, point_cloud=False, max_steps=3)
    td = env.rollout(10, policy=lambda td: td.set("action", _hold(td)))
    assert td.shape == (3,)
    assert td["next", "truncated"][-1].item() and td["next", "done"][-1].item()
    assert not td["next", "terminated"].any()


def test_set_state_restores_a_recorded_state_and_replays():
    env = _lift()
    td = env.reset(reset_seed=4)
    for _ in range(5):
        td = env.step(td.set("action", _hold(td)))["next"]
    s = env.get_state()
    first = []
    for _ in range(5):
        td = env.step(td.set("action", _hold(td)))["next"]
        first.append(td["observation"].clone())
    out = env.set_state(s)
    np.testing.assert_array_equal(env.get_state(), s)
    m, _ = _mj(env)
    adr = m.jnt_qposadr[m.body_jntadr[env._ep.obj_body]]
    np.testing.assert_allclose(out["object_pose"][:3].numpy(), s[1 + adr : 4 + adr], atol=1e-6)
    td = out
    for k in range(5):  # the same actions from the restored state replay the same motion
        td = env.step(td.set("action", _hold(td)))["next"]
        torch.testing.assert_close(td["observation"], first[k], atol=1e-4, rtol=0)
    with pytest.raises(ValueError, match="finite numbers"):
        env.set_state(s[:-1])


def test_make_robosuite_seeded_reset_is_reproducible():
    env = make_robosuite("square", seed=4)
    first = env.sim.data.qpos.copy()
    seeded_reset(env, 9)
    seeded_reset(env, 4)
    np.testing.assert_array_equal(env.sim.data.qpos, first)


def test_docstring_examples():
    result = doctest.testmod(robosuite_env, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


@pytest.mark.slow
def test_camera_images_in_a_subprocess():
    import subprocess
    import sys

    code = (
        "import os; os.environ['MUJOCO_GL'] = 'egl'\n"
        "from torchrl_hdp.envs.robosuite import RobosuiteEnv\n"
        "env = RobosuiteEnv('lift', seed=0, camera=True, camera_size=32, point_cloud=False)\n"
        "td = env.rollout(2)\n"
        "img = td['next', 'agentview_image']\n"
        "assert img.shape == (2, 32, 32, 3) and img.dtype.is_floating_point is False, img.shape\n"
        "assert img.float().std() > 1\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr[-2000:]


@pytest.mark.slow
def test_bench_robosuite_runs_tiny(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    out_md = tmp_path / "robosuite_env.md"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    out = subprocess.run(
        [sys.executable, str(root / "benchmarks" / "bench_robosuite.py"), "--steps", "3",
         "--repeats", "1", "--tasks", "lift", "--out", str(out_md)],
        env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr[-3000:]
    rows = [r for r in out_md.read_text().splitlines() if r.startswith("| Lift")]
    assert len(rows) == 4  # raw, env, env + cloud, target check
    assert all(float(r.split("|")[3]) > 0 for r in rows[:3])


def test_the_model_does_not_depend_on_numpys_global_state():
    """robosuite draws Lift's cube size while building the model, from numpy's global generator:
    two builds after different global draws must give the same cube (reproducible demos from
    worker processes), and the caller's global state is left as it was."""
    from torchrl_hdp.envs.robosuite_sim import make_robosuite

    sizes = []
    for state in (1, 2):
        np.random.seed(state)
        before = np.random.get_state()[1].copy()
        env = make_robosuite("lift", seed=0)
        assert np.array_equal(np.random.get_state()[1], before)
        m = env.sim.model._model
        sizes.append(m.geom("cube_g0").size.copy())
        env.close()
    assert np.array_equal(sizes[0], sizes[1])
