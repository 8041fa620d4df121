"""The haptic device's side of the ROS 2 bridge: the Phantom Omni / Geomagic Touch drivers' topics and
conventions, shared by the RosDevice FMU and ``hsi-cosim device-emulator --ros`` (docs/ros2.md).

Every driver here reads the device through OpenHaptics (HD_CURRENT_JOINT_ANGLES: turret, thigh and shin,
the shin's angle absolute, as the model's q3) and publishes sensor_msgs/JointState on
``<name>/joint_states``: positions only, named waist, shoulder, elbow (then the gimbal's yaw, pitch,
roll), with waist = +-turret, shoulder = thigh and elbow = shin - thigh. It takes the force to display,
in newtons, and hands it to OpenHaptics (HD_CURRENT_FORCE, the device's base frame: x right, y up, z
towards the user). The drivers differ in the sign of the waist, the force's message and its frame:

- ``omni_common``: omni_common's ``omni_state`` as ported to ROS 2 (KU Leuven ACRO's port): omni_msgs/
  OmniFeedback on ``phantom/force_feedback``, force in the device's frame, ``position`` the point its
  lock spring holds (mm); waist = -turret; 100 Hz; it starts locked (both buttons unlock it);
- ``phantom_omni``: the ROS 2 port of fsuarez6's phantom_omni: OmniFeedback in its ROS frame (x, -z, y) of
  the device's (it displays (F.x, F.z, -F.y)); waist = +turret;
- ``geomagic_touch``: Geomagic_Touch_ROS2_Drivers: geometry_msgs/WrenchStamped on ``<name>/force_feedback``,
  the device's frame, displayed only while the white button is held; waist = -turret; 1000 Hz.

The model's q_l are OpenHaptics' joint angles (less ``q_offset``, a calibration) and its X_l frame is the
device's; lengths in metres, so that F = J_l^-T u_l is in newtons.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from components.ros2.messages import CODECS, Template

JOINT_STATE = "sensor_msgs/msg/JointState"
JOINTS = ("waist", "shoulder", "elbow")  # the drivers' names of the arm's three joints
GIMBAL = ("yaw", "pitch", "roll")  # published at zero by the emulator, ignored by the bridge
MM = 1000.0  # OmniFeedback's position is in millimetres


@dataclass(frozen=True)
class Driver:
    """One driver's conventions."""
    source: str
    force_type: str  # the ROS type of the force command
    force: str  # its leaves f"{force}.x" .. carry the force
    position: str | None  # the leaves of OmniFeedback's lock position (mm), or None
    waist_sign: float  # waist = waist_sign * turret
    axes: tuple[int, int, int] = (0, 1, 2)  # message axis k is the device's axis axes[k] ...
    signs: tuple[float, float, float] = (1.0, 1.0, 1.0)  # ... times signs[k]

    def to_message(self, v: np.ndarray) -> list[float]:
        """A vector of the device's frame in the message's."""
        return [s * float(v[a]) for a, s in zip(self.axes, self.signs)]

    def from_message(self, m: list[float]) -> np.ndarray:
        """A vector of the message's frame in the device's."""
        out = np.empty(3)
        for k, (a, s) in enumerate(zip(self.axes, self.signs)):
            out[a] = s * m[k]
        return out


OMNI_FEEDBACK = "omni_msgs/msg/OmniFeedback"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
DRIVERS = {
    "omni_common": Driver("omni_common omni_state, ROS 2 port", OMNI_FEEDBACK, "force", "position", -1.0),
    "phantom_omni": Driver("fsuarez6/phantom_omni, ROS 2 port", OMNI_FEEDBACK, "force", "position", 1.0,
                           (0, 2, 1), (1.0, -1.0, 1.0)),
    "geomagic_touch": Driver("Geomagic_Touch_ROS2_Drivers", WRENCH_STAMPED, "wrench.force", None, -1.0),
}


def joints_from_state(driver: Driver, names: list[str], values: list[float]) -> np.ndarray | None:
    """OpenHaptics' (turret, thigh, shin) from a JointState's named values (positions or velocities), or
    None when one of the arm's joints is missing."""
    if len(values) != len(names):
        return None
    try:
        waist, shoulder, elbow = (float(values[names.index(j)]) for j in JOINTS)
    except ValueError:
        return None
    return np.array([waist / driver.waist_sign, shoulder, shoulder + elbow])


def state_from_joints(driver: Driver, q: np.ndarray) -> list[float]:
    """The JointState positions (waist, shoulder, elbow, then the gimbal at zero) of OpenHaptics' joints."""
    return [driver.waist_sign * float(q[0]), float(q[1]), float(q[2] - q[1]), 0.0, 0.0, 0.0]


class ForceMessage:
    """The driver's force command, its bytes made once and the force (and lock position) packed in place."""

    def __init__(self, driver: Driver, frame: str = "") -> None:
        codec = CODECS[driver.force_type]
        fields = {"header.frame_id": frame} if driver.force_type == WRENCH_STAMPED else {}
        self.template = Template(codec, codec.values(**fields))
        self.driver = driver
        self._force = self.template.field(f"{driver.force}.x", 3)
        self._position = self.template.field(f"{driver.position}.x", 3) if driver.position else None
        self._stamp = self.template.field("header.stamp.sec", 2) if driver.force_type == WRENCH_STAMPED else None
        self._force_at = codec.index[f"{driver.force}.x"]  # where a decoded message's force starts

    def encode(self, F: np.ndarray, X: np.ndarray, t_ns: int) -> bytes:
        """F (N) and the end-effector X (m), both in the device's frame, stamped t_ns where the type has one."""
        data = self.template.data
        packer, at = self._force
        packer.pack_into(data, at, *self.driver.to_message(F))
        if self._position is not None:
            packer, at = self._position
            packer.pack_into(data, at, *self.driver.to_message(X * MM))
        if self._stamp is not None:
            packer, at = self._stamp
            packer.pack_into(data, at, *divmod(t_ns, 1_000_000_000))
        return bytes(data)

    def decode(self, values: list) -> np.ndarray:
        """The force in the device's frame from a message's decoded leaves."""
        return self.driver.from_message(values[self._force_at:self._force_at + 3])


def joint_force(J: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The Cartesian force F = J_l^-T u_l whose joint torques J_l^T F are u_l (least squares at a singular
    pose)."""
    try:
        return np.linalg.solve(J.T, u)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(J.T, u, rcond=None)[0]


def clamp_norm(F: np.ndarray, f_max: float) -> tuple[np.ndarray, bool]:
    """F scaled down to |F| <= f_max (its direction kept), and whether it was."""
    norm = float(np.linalg.norm(F))
    if norm <= f_max:
        return F, False
    return F * (f_max / norm), True
