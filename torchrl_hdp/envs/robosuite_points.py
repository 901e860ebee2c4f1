"""Point clouds of MuJoCo geoms: uniform samples on the task object's outer surface.

The object's cloud (:func:`sample_object_points`) is drawn once, in the object's frame, and
placed with its pose every step (:func:`transform_points`); the frames and units are those of
:mod:`torchrl_hdp.envs.robosuite_sim`.

Example:
    >>> import numpy as np
    >>> pts = _box_surface(np.array([0.1, 0.2, 0.3]), 4, np.random.default_rng(0))
    >>> bool(np.isclose(np.abs(pts / [0.1, 0.2, 0.3]).max(axis=1), 1.0).all())  # on a face
    True
"""

from __future__ import annotations

import numpy as np

__all__ = ["sample_geom_points", "sample_object_points", "transform_points"]

_MJ_GEOM = {"plane": 0, "sphere": 2, "capsule": 3, "ellipsoid": 4, "cylinder": 5, "box": 6,
            "mesh": 7}  # fmt: skip


def _box_surface(size: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    sx, sy, sz = size
    areas = np.array([sy * sz, sy * sz, sx * sz, sx * sz, sx * sy, sx * sy])
    face = rng.choice(6, size=n, p=areas / areas.sum())
    p = rng.uniform(-1.0, 1.0, size=(n, 3)) * size
    axis, sign = face // 2, np.where(face % 2 == 0, 1.0, -1.0)
    p[np.arange(n), axis] = sign * size[axis]
    return p


def _cylinder_surface(r: float, h: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """Closed cylinder of radius r, half-height h along z."""
    side, cap = 2 * np.pi * r * 2 * h, np.pi * r * r
    part = rng.choice(3, size=n, p=np.array([side, cap, cap]) / (side + 2 * cap))
    th = rng.uniform(0, 2 * np.pi, n)
    rad = np.where(part == 0, r, r * np.sqrt(rng.uniform(0, 1, n)))
    z = np.where(part == 0, rng.uniform(-h, h, n), np.where(part == 1, h, -h))
    return np.stack([rad * np.cos(th), rad * np.sin(th), z], -1)


def _sphere_surface(r: float, n: int, rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return r * v / np.linalg.norm(v, axis=1, keepdims=True)


def _capsule_surface(r: float, h: float, n: int, rng: np.random.Generator) -> np.ndarray:
    side, caps = 2 * np.pi * r * 2 * h, 4 * np.pi * r * r
    on_side = rng.uniform(0, side + caps, n) < side
    th = rng.uniform(0, 2 * np.pi, n)
    p = np.stack([r * np.cos(th), r * np.sin(th), rng.uniform(-h, h, n)], -1)
    s = _sphere_surface(r, n, rng)
    s[:, 2] += np.where(s[:, 2] >= 0, h, -h)
    return np.where(on_side[:, None], p, s)


def _mesh_triangles(m, mesh_id: int) -> tuple[np.ndarray, np.ndarray]:
    """A mesh's triangles ``(nf, 3, 3)`` in its geom's frame and their areas ``(nf,)``."""
    v0, nv = int(m.mesh_vertadr[mesh_id]), int(m.mesh_vertnum[mesh_id])
    f0, nf = int(m.mesh_faceadr[mesh_id]), int(m.mesh_facenum[mesh_id])
    verts = np.asarray(m.mesh_vert[v0 : v0 + nv], dtype=np.float64)
    tri = verts[np.asarray(m.mesh_face[f0 : f0 + nf])]  # face indices are local to the mesh
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    return tri, area


def _mesh_surface(m, mesh_id: int, n: int, rng: np.random.Generator) -> np.ndarray:
    tri, area = _mesh_triangles(m, mesh_id)
    idx = rng.choice(len(tri), size=n, p=area / area.sum())
    u, w = rng.uniform(size=n), rng.uniform(size=n)
    flip = u + w > 1
    u, w = np.where(flip, 1 - u, u), np.where(flip, 1 - w, w)
    t = tri[idx]
    return t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + w[:, None] * (t[:, 2] - t[:, 0])


def _geom_area(m, g: int) -> float:
    t, s = int(m.geom_type[g]), m.geom_size[g]
    if t == _MJ_GEOM["box"]:
        return float(8 * (s[0] * s[1] + s[1] * s[2] + s[0] * s[2]))
    if t == _MJ_GEOM["cylinder"]:
        return float(2 * np.pi * s[0] * 2 * s[1] + 2 * np.pi * s[0] ** 2)
    if t == _MJ_GEOM["sphere"]:
        return float(4 * np.pi * s[0] ** 2)
    if t == _MJ_GEOM["capsule"]:
        return float(2 * np.pi * s[0] * 2 * s[1] + 4 * np.pi * s[0] ** 2)
    if t == _MJ_GEOM["mesh"]:
        return float(_mesh_triangles(m, int(m.geom_dataid[g]))[1].sum())
    raise ValueError(f"cannot sample points on geom {m.geom(g).name!r} of MuJoCo type {t}")


def sample_geom_points(m, g: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points uniform on the surface of geom ``g``, in the geom's own frame, metres.

    Supports boxes, cylinders, spheres, capsules and meshes (area-weighted triangles).

    Example:
        >>> m = env.sim.model._model  # doctest: +SKIP
        >>> pts = sample_geom_points(m, 0, 8, np.random.default_rng(0))  # doctest: +SKIP
    """
    t, s = int(m.geom_type[g]), np.asarray(m.geom_size[g], dtype=np.float64)
    if t == _MJ_GEOM["box"]:
        return _box_surface(s, n, rng)
    if t == _MJ_GEOM["cylinder"]:
        return _cylinder_surface(s[0], s[1], n, rng)
    if t == _MJ_GEOM["sphere"]:
        return _sphere_surface(s[0], n, rng)
    if t == _MJ_GEOM["capsule"]:
        return _capsule_surface(s[0], s[1], n, rng)
    if t == _MJ_GEOM["mesh"]:
        return _mesh_surface(m, int(m.geom_dataid[g]), n, rng)
    raise ValueError(f"cannot sample points on geom {m.geom(g).name!r} of MuJoCo type {t}")


def _strictly_inside(m, g: int, local: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """Which points (in geom ``g``'s frame) lie strictly inside the primitive geom ``g``.

    Meshes and other types report ``False`` (they are not used to hide other geoms' faces).
    """
    t, s = int(m.geom_type[g]), m.geom_size[g]
    if t == _MJ_GEOM["box"]:
        return (np.abs(local) < s - eps).all(1)
    if t == _MJ_GEOM["sphere"]:
        return np.linalg.norm(local, axis=1) < s[0] - eps
    if t == _MJ_GEOM["cylinder"]:
        radial = np.linalg.norm(local[:, :2], axis=1) < s[0] - eps
        return radial & (np.abs(local[:, 2]) < s[1] - eps)
    if t == _MJ_GEOM["capsule"]:
        z = np.clip(local[:, 2], -s[1], s[1])
        return np.linalg.norm(local - np.stack([0 * z, 0 * z, z], 1), axis=1) < s[0] - eps
    return np.zeros(len(local), dtype=bool)


def sample_object_points(
    env, n: int = 1024, seed: int | None = None, *, return_geoms: bool = False
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """``n`` points on the task object's outer surface, in the **object (root body) frame**,
    metres, ``(n, 3)`` float64.

    Points are drawn uniformly over the surfaces of the object's collision geoms (boxes,
    cylinders, spheres, capsules, meshes; area-weighted), and a point that lies strictly inside
    another primitive geom of the object (the overlapping corners of the square nut's bars) is
    drawn again, so the cloud is uniform over the union's outer surface. The points are rigidly
    attached to the object: world points are ``transform_points(points, object_pose(env))``.
    With ``return_geoms=True`` also returns the geom id of each point ``(n,)``.

    Example:
        >>> pts = sample_object_points(make_robosuite("lift"), 1024, seed=0)  # doctest: +SKIP
        >>> pts.shape  # doctest: +SKIP
        (1024, 3)
    """
    # robosuite_sim re-exports this module: its object readers are imported here, at call time
    from torchrl_hdp.envs.robosuite_sim import object_body_id, object_body_name, object_geom_ids

    m, d = env.sim.model._model, env.sim.data._data
    rng = np.random.default_rng(seed)
    geoms = [int(g) for g in object_geom_ids(env)]
    areas = np.array([_geom_area(m, g) for g in geoms])
    b = object_body_id(env)
    rb, xb = d.xmat[b].reshape(3, 3), d.xpos[b]
    frames = {g: (d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g]) for g in geoms}
    pts, ids, have = [], [], 0
    for _ in range(100):  # rejection rounds; one or two suffice for the robosuite objects
        counts = rng.multinomial(2 * (n - have), areas / areas.sum())
        for g, k in zip(geoms, counts):
            if k == 0:
                continue
            rg, xg = frames[g]
            world = sample_geom_points(m, g, int(k), rng) @ rg.T + xg
            keep = np.ones(len(world), dtype=bool)
            for h in geoms:
                if h != g:
                    rh, xh = frames[h]
                    keep &= ~_strictly_inside(m, h, (world - xh) @ rh)
            pts.append((world[keep] - xb) @ rb)  # world -> body: R_b^T (p - x_b)
            ids.append(np.full(int(keep.sum()), g))
            have += int(keep.sum())
        if have >= n:
            break
    else:
        raise RuntimeError(f"could not place {n} surface points on {object_body_name(env)!r}")
    out, gid = np.concatenate(pts), np.concatenate(ids)
    pick = rng.permutation(len(out))[:n]
    return (out[pick], gid[pick]) if return_geoms else out[pick]


def transform_points(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Object-frame points ``(N, 3)`` -> world frame with ``pose`` = pos (3) + quat xyzw (4).

    Example:
        >>> transform_points(np.zeros((1, 3)), np.array([1.0, 2, 3, 0, 0, 0, 1])).tolist()
        [[1.0, 2.0, 3.0]]
    """
    from torchrl_hdp.envs.rotation import quat_to_matrix

    r = quat_to_matrix(np.asarray(pose[3:7], dtype=np.float64))
    return np.asarray(points) @ r.T + np.asarray(pose[:3])
