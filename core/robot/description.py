"""The robot description: one URDF of iiwa 14 R820 + 2F-140 proxy + eye-in-hand D435i, used by
both PyBullet and Pinocchio.

Arm kinematics, inertials and meshes come from ``pybullet_data/kuka_iiwa/model.urdf`` (the
iiwa 14 R820; BSD-2, Krug & Stoyanov). Its links and joints are renamed ``iiwa_link_0..7`` /
``iiwa_joint_1..7``, its placeholder limits are replaced by :mod:`cell.core.robot.limits`, and
its meshes are referenced by absolute path inside the installed ``pybullet_data``. The gripper
and camera are generated here from :mod:`cell.core.robot.gripper`.

Frames (all right-handed, metres):

* ``iiwa_link_0`` — the robot base; z up, the arm's A1 axis. At ``q = 0`` the arm points up.
* :data:`FLANGE` (``flange``) — the media flange, 0.045 m beyond ``iiwa_link_7`` along its z
  axis (1.306 m above the base at ``q = 0``); z points out of the flange.
* :data:`TCP` (``tcp``) — the pads' centre, :data:`cell.core.robot.gripper.TCP_OFFSET`
  (0.1875 m) along the flange z axis, same orientation as the flange: **z is the approach
  direction** (out of the gripper), **y is the closing axis** (the ``left`` finger opens
  towards +y, the ``right`` one towards −y), x = y × z.
* :data:`CAMERA` (``camera_optical``) — the D435i colour camera's optical frame in OpenCV
  axes (x right, y down, z forward = viewing direction), placed by the hand-eye transform
  **T_flange_cam** (the flange is the frame a real robot reports, so hand-eye calibration is
  expressed against it). The default (:func:`default_T_flange_cam`) mounts the camera on the
  +x side of the gripper body, 0.10 m down the flange axis, looking along the tool z axis.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from cell.core.geometry import check_transform, make_transform, rot_z
from cell.core.robot import gripper as g
from cell.core.robot.limits import (
    JOINT_NAMES,
    POSITION_LOWER,
    POSITION_UPPER,
    TORQUE,
    VELOCITY,
)

BASE: str = "iiwa_link_0"
"""Name of the base link (the frame the arm is mounted by)."""
LINK_7: str = "iiwa_link_7"
"""Name of the last arm link."""
FLANGE: str = "flange"
"""Name of the flange frame (link)."""
GRIPPER_BODY: str = "gripper_body"
"""Name of the gripper body link."""
TCP: str = "tcp"
"""Name of the tool centre point frame (link), between the pads at their centre."""
CAMERA: str = "camera_optical"
"""Name of the eye-in-hand camera's optical frame (link), OpenCV axes."""
FINGER_LINKS: tuple[str, str] = ("gripper_finger_left", "gripper_finger_right")
"""Finger link names (left opens towards tool +y, right towards tool −y)."""
FINGER_JOINT_NAMES: tuple[str, str] = ("gripper_finger_left_joint", "gripper_finger_right_joint")
"""Prismatic finger joints; each position (m) is half the opening, in [0, STROKE/2]."""
ARM_JOINT_NAMES: tuple[str, ...] = JOINT_NAMES
"""The 7 arm joint names (``iiwa_joint_1`` .. ``iiwa_joint_7``)."""

FLANGE_OFFSET: float = 0.045
"""Distance (m) from ``iiwa_link_7`` to the flange along link 7's z axis."""

HOME_Q: np.ndarray = np.array([0.0, 0.5005, 0.0, -0.9827, 0.0, 1.6584, 0.0])
"""Home configuration (rad): elbow up (A4 at 0.73 m), A1/A3/A5/A7 at zero, the tool z axis
(and the camera) pointing straight down at a table in front of the robot. In the base frame
the TCP is at (0.60, 0, 0.45) m with tool x = −x_base, y = +y_base, z = −z_base; the camera
optical centre is at (0.54, 0, 0.5375) m with image x = +y_base and image y (down) = +x_base."""
HOME_Q.setflags(write=False)

CAMERA_HOUSING: tuple[float, float, float] = (0.090, 0.025, 0.025)
"""D435i housing (x, y, z) in the camera optical frame (m); it sits just behind the lens."""

_PYBULLET_ARM = "kuka_iiwa/model.urdf"
_URDF_VERSION = "1"


def default_T_flange_cam() -> np.ndarray:
    """Default hand-eye transform T_flange_cam (4×4, metres): the camera optical frame in the
    flange frame. Optical centre at (0.06, 0, 0.10) m, viewing along the flange z axis, image x
    along the flange +y axis and image y (down) along the flange −x axis."""
    return make_transform(rot_z(np.pi / 2.0), [0.06, 0.0, 0.10])


def pybullet_data_dir() -> Path:
    """The installed ``pybullet_data`` folder."""
    import pybullet_data

    return Path(pybullet_data.getDataPath())


def _fmt(values: np.ndarray | tuple[float, ...] | list[float]) -> str:
    return " ".join(f"{float(v):.15g}" for v in values)


def _rpy(R: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw (R = Rz(y) Ry(p) Rx(r)) of a rotation matrix."""
    sy = -R[2, 0]
    pitch = float(np.arcsin(np.clip(sy, -1.0, 1.0)))
    if abs(abs(sy) - 1.0) < 1e-9:
        roll = 0.0
        yaw = float(np.arctan2(-R[0, 1], R[1, 1]))
    else:
        roll = float(np.arctan2(R[2, 1], R[2, 2]))
        yaw = float(np.arctan2(R[1, 0], R[0, 0]))
    return np.array([roll, pitch, yaw])


def _origin(parent: ET.Element, xyz: tuple[float, ...] | np.ndarray, rpy: tuple[float, ...] | np.ndarray = (0, 0, 0)) -> None:
    ET.SubElement(parent, "origin", xyz=_fmt(xyz), rpy=_fmt(rpy))


def _inertial(link: ET.Element, mass: float, size: tuple[float, float, float] | None = None,
              xyz: tuple[float, ...] = (0, 0, 0)) -> None:
    """A box inertia of ``mass`` (kg) and ``size`` (m); a tiny point-like one when size is None."""
    el = ET.SubElement(link, "inertial")
    _origin(el, xyz)
    ET.SubElement(el, "mass", value=f"{mass:.9g}")
    if size is None:
        ixx = iyy = izz = 1e-6
    else:
        a, b, c = size
        ixx, iyy, izz = (mass * (b * b + c * c) / 12, mass * (a * a + c * c) / 12, mass * (a * a + b * b) / 12)
    ET.SubElement(el, "inertia", ixx=f"{ixx:.9g}", ixy="0", ixz="0", iyy=f"{iyy:.9g}", iyz="0", izz=f"{izz:.9g}")


def _box(link: ET.Element, size: tuple[float, ...], xyz: tuple[float, ...], material: str, *,
         collision: bool = True) -> None:
    for tag in ("visual", "collision") if collision else ("visual",):
        el = ET.SubElement(link, tag)
        _origin(el, xyz)
        geom = ET.SubElement(el, "geometry")
        ET.SubElement(geom, "box", size=_fmt(size))
        if tag == "visual":
            ET.SubElement(el, "material", name=material)


def _fixed(robot: ET.Element, name: str, parent: str, child: str, T: np.ndarray) -> None:
    j = ET.SubElement(robot, "joint", name=name, type="fixed")
    _origin(j, T[:3, 3], _rpy(T[:3, :3]))
    ET.SubElement(j, "parent", link=parent)
    ET.SubElement(j, "child", link=child)


def _arm(robot: ET.Element) -> None:
    """Copy the pybullet_data iiwa links and joints into ``robot``, renamed, with our limits."""
    src_dir = pybullet_data_dir() / "kuka_iiwa"
    src = ET.parse(src_dir / "model.urdf").getroot()
    rename = {f"lbr_iiwa_link_{i}": f"iiwa_link_{i}" for i in range(8)}
    rename.update({f"lbr_iiwa_joint_{i}": f"iiwa_joint_{i}" for i in range(1, 8)})
    for el in src:
        if el.tag == "link":
            el.set("name", rename[el.get("name", "")])
            for mesh in el.iter("mesh"):
                mesh.set("filename", str((src_dir / mesh.get("filename", "")).resolve()))
            robot.append(el)
        elif el.tag == "joint":
            name = rename[el.get("name", "")]
            i = JOINT_NAMES.index(name)
            el.set("name", name)
            for tag in ("parent", "child"):
                sub = el.find(tag)
                assert sub is not None
                sub.set("link", rename[sub.get("link", "")])
            lim = el.find("limit")
            assert lim is not None
            lim.attrib.clear()
            lim.set("effort", f"{TORQUE[i]:.9g}")
            lim.set("lower", f"{POSITION_LOWER[i]:.12g}")
            lim.set("upper", f"{POSITION_UPPER[i]:.12g}")
            lim.set("velocity", f"{VELOCITY[i]:.12g}")
            robot.append(el)


def _gripper(robot: ET.Element) -> None:
    _fixed(robot, "flange_joint", LINK_7, FLANGE, make_transform(t=[0, 0, FLANGE_OFFSET]))
    link = ET.SubElement(robot, "link", name=FLANGE)
    _inertial(link, 1e-3)

    bx, by, bz = g.BODY_SIZE
    _fixed(robot, "gripper_body_joint", FLANGE, GRIPPER_BODY, np.eye(4))
    link = ET.SubElement(robot, "link", name=GRIPPER_BODY)
    _inertial(link, g.BODY_MASS, g.BODY_SIZE, (0, 0, bz / 2))
    _box(link, g.BODY_SIZE, (0, 0, bz / 2), "GripperBody")

    px, pt, pz = g.PAD_SIZE
    kt = 0.012  # knuckle thickness along the closing axis
    for name, jname, sign in zip(FINGER_LINKS, FINGER_JOINT_NAMES, (1.0, -1.0)):
        j = ET.SubElement(robot, "joint", name=jname, type="prismatic")
        _origin(j, (0, 0, bz))
        ET.SubElement(j, "parent", link=GRIPPER_BODY)
        ET.SubElement(j, "child", link=name)
        ET.SubElement(j, "axis", xyz=_fmt((0, sign, 0)))
        ET.SubElement(j, "limit", lower="0", upper=f"{g.STROKE / 2:.9g}",
                      effort=f"{2 * g.FORCE_MAX:.9g}", velocity=f"{g.SPEED_MAX / 2:.9g}")
        ET.SubElement(j, "dynamics", damping="0", friction="0")
        link = ET.SubElement(robot, "link", name=name)
        pad_c = (0.0, sign * pt / 2, g.KNUCKLE_LENGTH + pz / 2)
        _inertial(link, g.FINGER_MASS, (px, pt, pz), pad_c)
        _box(link, (px, kt, g.KNUCKLE_LENGTH), (0.0, sign * (g.KNUCKLE_RECESS + kt / 2), g.KNUCKLE_LENGTH / 2), "Finger")
        _box(link, g.PAD_SIZE, pad_c, "Pad")


def _frames(robot: ET.Element, T_flange_cam: np.ndarray) -> None:
    _fixed(robot, "tcp_joint", FLANGE, TCP, make_transform(t=[0, 0, g.TCP_OFFSET]))
    link = ET.SubElement(robot, "link", name=TCP)
    _inertial(link, 1e-3)
    _fixed(robot, "camera_joint", FLANGE, CAMERA, T_flange_cam)
    link = ET.SubElement(robot, "link", name=CAMERA)
    hz = CAMERA_HOUSING[2]
    _inertial(link, 0.072, CAMERA_HOUSING, (0, 0, -hz / 2 - 1e-3))
    _box(link, CAMERA_HOUSING, (0, 0, -hz / 2 - 1e-3), "Camera")


def robot_urdf_string(T_flange_cam: np.ndarray | None = None) -> str:
    """The URDF text of arm + gripper + camera, deterministic for a given ``T_flange_cam``
    (4×4 hand-eye transform, metres; :func:`default_T_flange_cam` when None)."""
    T = default_T_flange_cam() if T_flange_cam is None else np.array(check_transform(T_flange_cam, "T_flange_cam"))
    robot = ET.Element("robot", name="iiwa14_2f140_d435i")
    robot.append(ET.Comment(
        " Generated by cell.core.robot.description - do not edit. Arm links, inertials and meshes:"
        " pybullet_data/kuka_iiwa/model.urdf (BSD-2, (c) 2015 Robert Krug & Todor Stoyanov, AASS,"
        " Orebro University). Limits: cell.core.robot.limits. "))
    for name, rgba in (("Grey", "0.2 0.2 0.2 1"), ("Orange", "1 0.4235 0.0392 1"), ("Blue", "0.5 0.7 1 1"),
                       ("GripperBody", "0.15 0.15 0.15 1"), ("Finger", "0.3 0.3 0.3 1"),
                       ("Pad", "0.05 0.05 0.05 1"), ("Camera", "0.6 0.6 0.62 1")):
        mat = ET.SubElement(robot, "material", name=name)
        ET.SubElement(mat, "color", rgba=rgba)
    _arm(robot)
    _gripper(robot)
    _frames(robot, T)
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def cache_dir() -> Path:
    """Folder the generated model files go to: ``$CELL_CACHE_DIR/robot`` if set, else
    ``~/.cache/cell/robot``, else a folder under the system temp dir if home is not writable."""
    root = os.environ.get("CELL_CACHE_DIR")
    candidates = [Path(root) / "robot"] if root else []
    candidates += [Path.home() / ".cache" / "cell" / "robot", Path(tempfile.gettempdir()) / "cell-cache" / "robot"]
    for c in candidates:
        try:
            c.mkdir(parents=True, exist_ok=True)
            if os.access(c, os.W_OK):
                return c
        except OSError:
            continue
    raise OSError("no writable cache folder for the robot model")


def robot_urdf_path(T_flange_cam: np.ndarray | None = None) -> Path:
    """Write (once) and return the path of the robot URDF for ``T_flange_cam`` (see
    :func:`robot_urdf_string`). The file name holds a hash of the content, so different
    hand-eye transforms or pybullet_data versions never collide; writes are atomic."""
    text = robot_urdf_string(T_flange_cam)
    digest = hashlib.sha256((_URDF_VERSION + text).encode()).hexdigest()[:16]
    path = cache_dir() / f"iiwa14_2f140_d435i_{digest}.urdf"
    if not path.exists() or path.read_text() != text:
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".urdf.tmp")
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    return path
