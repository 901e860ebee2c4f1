"""The Tilt task's models: its geometry, the table-and-wall arena and the Panda gripper's changes.

The values and the reasons for them are in :mod:`torchrl_hdp.envs.tilt` (the task's docstring);
this module builds the MJCF pieces that :class:`~torchrl_hdp.envs.tilt.Tilt` loads.
"""

from __future__ import annotations

import numpy as np
from robosuite.models.arenas import TableArena
from robosuite.utils.mjcf_utils import array_to_string, new_geom

__all__ = [
    "TableWallArena",
    "TABLE_FULL_SIZE",
    "TABLE_TOP_Z",
    "WALL_HALF_SIZE",
    "WALL_CENTER_Y",
    "WALL_FACE_Y",
    "BOX_HALF_SIZE_RANGE",
    "BOX_X_RANGE",
    "BOX_Y_RANGE",
    "BOX_YAW_RANGE",
    "CONTACT_SOLREF",
    "CONTACT_SOLIMP",
    "TABLE_FRICTION",
    "WALL_FRICTION",
    "FINGER_FRICTION",
    "LIP_ANGLE",
    "LIP_POS",
    "LIP_HALF_SIZE",
    "LIP_QUAT",
]

TABLE_FULL_SIZE = (0.7, 0.7, 0.05)
TABLE_TOP_Z = 0.8
WALL_HALF_SIZE = (0.35, 0.025, 0.075)
WALL_CENTER_Y = 0.325
#: the wall's face toward the robot's workspace (the plane the box is pushed against)
WALL_FACE_Y = WALL_CENTER_Y - WALL_HALF_SIZE[1]
#: box half-size bounds (low, high), metres: full sizes 8-16 x 8-16 x 2-5 cm
BOX_HALF_SIZE_RANGE = ((0.04, 0.04, 0.01), (0.08, 0.08, 0.025))
BOX_X_RANGE = (-0.05, 0.05)
BOX_Y_RANGE = (0.05, 0.15)
BOX_YAW_RANGE = (-np.pi / 6, np.pi / 6)
#: MuJoCo contact parameters of the box, table and wall (stiffer than robosuite's default
#: (0.02, 1) / (0.9, 0.95, 0.001), with which a pushed box sinks 5-9 mm into the wall)
CONTACT_SOLREF = (0.005, 1.0)
CONTACT_SOLIMP = (0.99, 0.99, 0.001)
#: sliding / torsional / rolling friction of the table top and of the wall (smooth surfaces: the
#: push slides the box to the wall, and the tilted box's edges slide on both instead of jamming)
TABLE_FRICTION = (0.4, 5e-3, 1e-4)
WALL_FRICTION = (0.3, 5e-3, 1e-4)
#: MuJoCo contact priority of the table and wall geoms: their friction is used against the box's
_ARENA_PRIORITY = "1"
#: sliding / torsional / rolling friction of the Panda finger collision meshes in this task (the
#: pads' own value; robosuite's mesh default is 1): the demonstrator's 45-degree edge pinch needs it
FINGER_FRICTION = (2.0, 0.005, 0.0001)
#: the finger geoms (robosuite's names, before the robot prefix) that get :data:`FINGER_FRICTION`
_FINGER_MESHES = ("finger1_collision", "finger2_collision")
#: the lip's incline (deg from the finger's cross-section): a wedge under a lifted box corner
LIP_ANGLE = 20.0


def _wedge(angle: float, length: float, thickness: float, tip_y: float, low_z: float):
    """Pose of a thin plate in the fingertip body's frame: its outer edge at ``tip_y``, its lowest
    point at ``low_z`` (toward the tip), sloping ``angle`` degrees back up toward the finger."""
    a = np.radians(angle)
    along = np.array([0.0, -np.cos(a), np.sin(a)])  # plate axis: outward and toward the tip
    up = np.array([0.0, -np.sin(a), -np.cos(a)])  # the incline's normal: outward, toward the hand
    edge = np.array([0.0, tip_y, low_z - thickness * np.cos(a)])  # the outer upper edge
    centre = edge - length / 2 * along - thickness / 2 * up
    b = np.pi - a  # rotation about the body's x taking the plate's own y onto `along`
    return (
        tuple(float(x) for x in centre.round(6)),
        (0.009, length / 2, thickness / 2),
        (float(np.cos(b / 2)), float(np.sin(b / 2)), 0.0, 0.0),
    )


#: the lip on the right (wall-side while pushing) fingertip, in the ``finger_joint2_tip`` body's
#: frame (-y = outward, away from the other finger; +z = toward the tip), metres: a 1.2 mm plate,
#: 1.8 cm wide, sticking out to 2.0 cm beyond the finger's outer face at the fingertip and sloping
#: :data:`LIP_ANGLE` back up toward the finger (a spatula). Its outer upper edge is what pushes
#: the far face and, once the drag has lifted the box's far end, slides under its bottom face
LIP_POS, LIP_HALF_SIZE, LIP_QUAT = _wedge(LIP_ANGLE, 0.016, 0.0012, -0.02, 0.003)


def _tilt_gripper(robot) -> None:
    """Give the robot's Panda gripper the Tilt fingers: pad friction on the meshes, the lip."""
    gripper = robot.gripper["right"]
    prefix = gripper.naming_prefix
    for geom in robot.robot_model.worldbody.iter("geom"):
        if (geom.get("name") or "").endswith(_FINGER_MESHES):
            geom.set("friction", array_to_string(FINGER_FRICTION))
    for body in robot.robot_model.worldbody.iter("body"):
        if body.get("name") == f"{prefix}finger_joint2_tip":
            size, pos = array_to_string(LIP_HALF_SIZE), array_to_string(LIP_POS)
            quat = array_to_string(LIP_QUAT)
            body.append(new_geom(f"{prefix}finger2_lip_collision", "box", size, pos=pos, group=0,
                                 quat=quat, friction=array_to_string(FINGER_FRICTION),
                                 contype="1", conaffinity="1"))  # fmt: skip
            body.append(new_geom(f"{prefix}finger2_lip_visual", "box", size, pos=pos, group=1,
                                 quat=quat, contype="0", conaffinity="0",
                                 rgba="0.5 0.5 0.5 1"))  # fmt: skip
    # the finger readers (finger_contacts, important_geoms["right_finger"]) see the lip
    base = type(gripper)
    geoms = {k: list(v) for k, v in base._important_geoms.fget(gripper).items()}
    geoms["right_finger"].append("finger2_lip_collision")
    gripper.__class__ = type(f"Tilt{base.__name__}", (base,),
                             {"_important_geoms": property(lambda self: geoms)})  # fmt: skip


class TableWallArena(TableArena):
    """robosuite's ``TableArena`` plus a fixed wall along the table's +y edge.

    The wall is two geoms of the table body, ``wall_collision`` and ``wall_visual``, a box of
    half-size ``wall_half_size`` centred at ``(0, wall_center_y)`` (table frame) standing on the
    table top. The table's and the wall's collision geoms get the contact ``solref`` / ``solimp``,
    the frictions ``table_friction`` / ``wall_friction`` and contact priority 1 (so those frictions,
    not the larger one of the pair, act on the box and the fingers).

    Example:
        >>> arena = TableWallArena()
        >>> arena.wall_collision.get("name")
        'wall_collision'
    """

    def __init__(
        self,
        table_full_size: tuple[float, float, float] = TABLE_FULL_SIZE,
        table_friction: tuple[float, float, float] = TABLE_FRICTION,
        table_offset: tuple[float, float, float] = (0.0, 0.0, TABLE_TOP_Z),
        wall_half_size: tuple[float, float, float] = WALL_HALF_SIZE,
        wall_center_y: float = WALL_CENTER_Y,
        solref: tuple[float, float] = CONTACT_SOLREF,
        solimp: tuple[float, float, float] = CONTACT_SOLIMP,
        wall_friction: tuple[float, float, float] = WALL_FRICTION,
    ) -> None:
        super().__init__(
            table_full_size=table_full_size, table_friction=table_friction,
            table_offset=table_offset,
        )  # fmt: skip
        self.wall_half_size = np.asarray(wall_half_size, dtype=np.float64)
        self.wall_center_y = float(wall_center_y)
        pos = [0.0, self.wall_center_y, self.table_half_size[2] + self.wall_half_size[2]]
        size = array_to_string(self.wall_half_size)
        self.wall_collision = new_geom(
            "wall_collision", "box", size, pos=array_to_string(pos), group=0,
            friction=array_to_string(wall_friction), solref=array_to_string(solref),
            solimp=array_to_string(solimp), priority=_ARENA_PRIORITY,
        )  # fmt: skip
        self.table_collision.set("solref", array_to_string(solref))
        self.table_collision.set("solimp", array_to_string(solimp))
        self.table_collision.set("priority", _ARENA_PRIORITY)
        self.wall_visual = new_geom(
            "wall_visual", "box", size, pos=array_to_string(pos), group=1, conaffinity="0",
            contype="0", rgba="0.6 0.6 0.65 1",
        )  # fmt: skip
        self.table_body.append(self.wall_collision)
        self.table_body.append(self.wall_visual)

