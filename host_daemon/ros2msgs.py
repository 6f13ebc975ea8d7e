"""ROS 2 messages of a recording: the topics and their `.msg` schemas (as `ros2 bag record`
writes them), the per-frame `Snapshot`, and its messages both as dicts (for a generic CDR
encoder) and as hand-written CDR encoders that produce the same bytes ~10x faster."""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from host_daemon.control import ArmState, slack_bits
from host_daemon.kinematics import (
    ERROR_FORMS,
    forward_kinematics,
    homogeneous,
    rotation_b_e,
    transform_v_b,
    transform_w_v,
)
from host_daemon.sample import CycleSample
from host_daemon.util import enum_name
from protocol import messages as m

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

# ------------------------------------------------------------------------------------------------
# schemas (ROS 2 .msg text, concatenated with their dependencies as `ros2 bag record` writes them)
# ------------------------------------------------------------------------------------------------

_SEP = "=" * 80 + "\n"
_TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
_HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
_VECTOR3 = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
_POINT = "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"
_QUATERNION = "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"


def _msgdef(main: str, *deps: str) -> str:
    return main + "".join(_SEP + d for d in deps)


IMU_MSGDEF = _msgdef(
    "std_msgs/Header header\n"
    "geometry_msgs/Quaternion orientation\n"
    "float64[9] orientation_covariance\n"
    "geometry_msgs/Vector3 angular_velocity\n"
    "float64[9] angular_velocity_covariance\n"
    "geometry_msgs/Vector3 linear_acceleration\n"
    "float64[9] linear_acceleration_covariance\n",
    _HEADER, _TIME, _QUATERNION, _VECTOR3)

POSE_STAMPED_MSGDEF = _msgdef(
    "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
    _HEADER, _TIME,
    "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\n"
    "geometry_msgs/Quaternion orientation\n",
    _POINT, _QUATERNION)

TF_MESSAGE_MSGDEF = _msgdef(
    "geometry_msgs/TransformStamped[] transforms\n",
    "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\n"
    "geometry_msgs/Transform transform\n",
    _HEADER, _TIME,
    "MSG: geometry_msgs/Transform\ngeometry_msgs/Vector3 translation\n"
    "geometry_msgs/Quaternion rotation\n",
    _VECTOR3, _QUATERNION)

STRING_MSGDEF = "string data\n"

TENDON_STATE_MSGDEF = _msgdef(
    "# The tendon loop at one telemetry frame (SI). Tendon i sits at (i-1) pi/2 in B.\n"
    "std_msgs/Header header\n"
    "uint32 telemetry_seq\n"
    "uint32 board_time_us  # the board's raw clock (wraps at 2^32)\n"
    "float64[4] torque_nm\n"
    "float64[4] motor_angle_rad\n"
    "float64[4] motor_velocity_rad_s\n"
    "bool[4] slack  # status_flags bits 0-3\n"
    "uint16 status_flags\n"
    "uint16 fault_flags\n"
    "uint8 mode  # protocol Mode: 0 IDLE ...\n"
    "string mode_name\n",
    _HEADER, _TIME)

CONTROLLER_STATE_MSGDEF = _msgdef(
    "# The outer loop at one telemetry frame. Angles in rad; targets NaN when no target runs.\n"
    "std_msgs/Header header\n"
    "float64 time_s  # the daemon's clock (ArmState.time_s)\n"
    "float64 theta\n"
    "float64 phi\n"
    "float64 theta_d\n"
    "float64 phi_d\n"
    "float64 e_x  # eq. 17-19 as the controller used it ([loop] error_form), on x_B (T1/T3)\n"
    "float64 e_y  # on y_B (T2/T4); NaN when the controller did not run\n"
    "float64 ee_roll\n"
    "float64 ee_pitch\n"
    "string controller\n"
    "string run_mode\n"
    "bool initialized\n",
    _HEADER, _TIME)

GROUND_TRUTH_MSGDEF = _msgdef(
    "# The emulated board's ground truth (its VICON), one line of `aecom-board --truth`.\n"
    "std_msgs/Header header\n"
    "float64 t_s  # board time\n"
    "float64 theta\n"
    "float64 phi\n"
    "float64[3] ee_pos_b_m\n"
    "float64[4] ee_quat_b_wxyz\n"
    "float64[3] ee_pos_w_m\n"
    "float64[4] ee_quat_w_wxyz\n"
    "float64[] joint_angles_rad\n"
    "float64[4] tension_n\n"
    "bool[4] slack\n"
    "float64 payload_kg\n"
    "uint8 mode\n"
    "uint32 resets\n",
    _HEADER, _TIME)

#: topic -> (schema name, schema text)
TOPICS: dict[str, tuple[str, str]] = {
    "/aecom/imu/ee": ("sensor_msgs/msg/Imu", IMU_MSGDEF),
    "/aecom/imu/base": ("sensor_msgs/msg/Imu", IMU_MSGDEF),
    "/aecom/ee_pose": ("geometry_msgs/msg/PoseStamped", POSE_STAMPED_MSGDEF),
    "/aecom/ee_pose_world": ("geometry_msgs/msg/PoseStamped", POSE_STAMPED_MSGDEF),
    "/tf": ("tf2_msgs/msg/TFMessage", TF_MESSAGE_MSGDEF),
    "/tf_static": ("tf2_msgs/msg/TFMessage", TF_MESSAGE_MSGDEF),
    "/aecom/tendons": ("aecom_msgs/msg/TendonState", TENDON_STATE_MSGDEF),
    "/aecom/controller": ("aecom_msgs/msg/ControllerState", CONTROLLER_STATE_MSGDEF),
    "/aecom/events": ("std_msgs/msg/String", STRING_MSGDEF),
    "/aecom/truth": ("aecom_msgs/msg/GroundTruth", GROUND_TRUTH_MSGDEF),
    "/aecom/truth/ee_pose": ("geometry_msgs/msg/PoseStamped", POSE_STAMPED_MSGDEF),
}

#: the default frame ids (docs/estimation.md); `Frames` renames them ([frames] of the config)
FRAME_W, FRAME_V, FRAME_B, FRAME_E = "W", "V", "B", "E"
FRAME_IMU_EE, FRAME_IMU_BASE = "imu_ee", "imu_base"


@dataclass(frozen=True)
class Frames:
    """The frame ids a recording and the live view write: world W, UAV body V, arm base B,
    end effector E and the two IMUs. REP-105 names: world="map" (or "odom"),
    uav="base_link", the others below it."""

    world: str = FRAME_W
    uav: str = FRAME_V
    base: str = FRAME_B
    ee: str = FRAME_E
    imu_ee: str = FRAME_IMU_EE
    imu_base: str = FRAME_IMU_BASE


DEFAULT_FRAMES = Frames()

#: the QoS a topic is offered with, as `ros2 bag record` writes it (rosbag2 metadata version 9):
#: /tf_static transient_local depth 1 (a late subscriber gets it), the rest volatile
_QOS_INFINITE = {"sec": 9223372036, "nsec": 854775807}


def offered_qos(topic: str) -> list[dict[str, Any]]:
    """`offered_qos_profiles` of a topic (one publisher: the daemon)."""
    static = topic == "/tf_static"
    return [{"history": "keep_last", "depth": 1 if static else 10, "reliability": "reliable",
             "durability": "transient_local" if static else "volatile",
             "deadline": dict(_QOS_INFINITE), "lifespan": dict(_QOS_INFINITE),
             "liveliness": "automatic", "liveliness_lease_duration": dict(_QOS_INFINITE),
             "avoid_ros_namespace_conventions": False}]


def qos_yaml(topic: str, indent: int = 0) -> str:
    """`offered_qos(topic)` as YAML block text (what rosbag2 puts in a channel's metadata)."""
    pad = " " * indent
    lines: list[str] = []
    for prof in offered_qos(topic):
        first = True
        for key, value in prof.items():
            lead = f"{pad}- " if first else f"{pad}  "
            first = False
            if isinstance(value, dict):
                lines.append(f"{lead}{key}:")
                lines += [f"{pad}    {k}: {v}" for k, v in value.items()]
            else:
                text = str(value).lower() if isinstance(value, bool) else str(value)
                lines.append(f"{lead}{key}: {text}")
    return "\n".join(lines)
#: R_V^B = Rx(pi) as [w, x, y, z]; the EE IMU frame is E Rx(pi); the base IMU frame is V
Q_RX_PI: Quat = (0.0, 1.0, 0.0, 0.0)
Q_IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)

_ZERO9 = [0.0] * 9


# ------------------------------------------------------------------------------------------------
# small helpers
# ------------------------------------------------------------------------------------------------

def quat_from_rot(r: Any) -> Quat:
    """[w, x, y, z] of a rotation matrix (Shepperd's method, w >= 0)."""
    r00, r01, r02 = float(r[0][0]), float(r[0][1]), float(r[0][2])
    r10, r11, r12 = float(r[1][0]), float(r[1][1]), float(r[1][2])
    r20, r21, r22 = float(r[2][0]), float(r[2][1]), float(r[2][2])
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(1.0 + tr)
        w, x, y, z = 0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        w, x, y, z = (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        w, x, y, z = (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        w, x, y, z = (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)


def stamp(t_ns: int) -> dict[str, int]:
    """builtin_interfaces/Time of a nanosecond count."""
    t_ns = max(0, int(t_ns))
    return {"sec": t_ns // 1_000_000_000, "nanosec": t_ns % 1_000_000_000}


def seconds_to_ns(t_s: float) -> int:
    return max(0, round(t_s * 1e9))


def _quat_msg(q_wxyz: Sequence[float]) -> dict[str, float]:
    return {"x": float(q_wxyz[1]), "y": float(q_wxyz[2]), "z": float(q_wxyz[3]),
            "w": float(q_wxyz[0])}


def _vec_msg(v: Sequence[float]) -> dict[str, float]:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


def _pose_msg(t_ns: int, frame: str, pos: Sequence[float], q_wxyz: Sequence[float]
              ) -> dict[str, Any]:
    return {"header": {"stamp": stamp(t_ns), "frame_id": frame},
            "pose": {"position": _vec_msg(pos), "orientation": _quat_msg(q_wxyz)}}


def _tf(t_ns: int, parent: str, child: str, pos: Sequence[float], q_wxyz: Sequence[float]
        ) -> dict[str, Any]:
    return {"header": {"stamp": stamp(t_ns), "frame_id": parent}, "child_frame_id": child,
            "transform": {"translation": _vec_msg(pos), "rotation": _quat_msg(q_wxyz)}}


def truth_messages(rec: Mapping[str, Any], t_ns: int, frames: Frames = DEFAULT_FRAMES
                   ) -> list[tuple[str, dict[str, Any]]]:
    """/aecom/truth and /aecom/truth/ee_pose (dicts) of one line of the board's truth file."""
    hdr = {"stamp": stamp(t_ns), "frame_id": frames.base}
    q_b = [float(x) for x in rec.get("ee_quat_b_wxyz", Q_IDENTITY)]
    p_b = [float(x) for x in rec.get("ee_pos_b_m", (0.0, 0.0, 0.0))]
    truth = {
        "header": hdr, "t_s": float(rec["t_s"]), "theta": float(rec.get("theta_rad", 0.0)),
        "phi": float(rec.get("phi_rad", 0.0)), "ee_pos_b_m": p_b, "ee_quat_b_wxyz": q_b,
        "ee_pos_w_m": [float(x) for x in rec.get("ee_pos_w_m", (0.0, 0.0, 0.0))],
        "ee_quat_w_wxyz": [float(x) for x in rec.get("ee_quat_w_wxyz", Q_IDENTITY)],
        "joint_angles_rad": [float(x) for x in rec.get("joint_angles_rad", ())],
        "tension_n": [float(x) for x in rec.get("tension_n", (0.0,) * 4)],
        "slack": [bool(x) for x in rec.get("slack", (False,) * 4)],
        "payload_kg": float(rec.get("payload_kg", 0.0)),
        "mode": int(rec.get("mode", 0)) & 0xFF, "resets": int(rec.get("resets", 0))}
    out = [("/aecom/truth", truth),
           ("/aecom/truth/ee_pose", _pose_msg(t_ns, frames.base, p_b, q_b))]
    if rec.get("uav_pos_w_m") is not None:  # a flying base: its true W -> V as V_truth
        out.append(("/tf", {"transforms": [_tf(t_ns, frames.world, frames.uav + "_truth",
                                               rec["uav_pos_w_m"], rec["uav_quat_w_wxyz"])]}))
    return out


@dataclass
class Snapshot:
    """Everything one telemetry frame records. `Recorder.attach` builds these from a daemon;
    tests and offline converters can build them by hand."""

    state: ArmState
    #: the recording clock (board time, s); None: `state.time_s`
    board_time_s: float | None = None
    ee_gyro_rad_s: Vec3 = (0.0, 0.0, 0.0)
    ee_accel_m_s2: Vec3 = (0.0, 0.0, 0.0)
    base_gyro_rad_s: Vec3 = (0.0, 0.0, 0.0)
    base_accel_m_s2: Vec3 = (0.0, 0.0, 0.0)
    #: the filters' attitudes R_W^S, [w, x, y, z]
    q_ee_wxyz: Quat = Q_IDENTITY
    q_base_wxyz: Quat = Q_IDENTITY
    theta_d: float = math.nan
    phi_d: float = math.nan
    controller: str = ""
    run_mode: str = ""
    initialized: bool = False
    uav_position_m: Vec3 = (0.0, 0.0, 0.0)
    uav_quat_wxyz: Quat = Q_IDENTITY
    #: the board's raw clock of the frame (0 when unknown)
    board_time_us: int = 0
    #: the configuration error (e_x, e_y) the controller used (NaN: it did not run); None:
    #: computed here from the target in `error_form` (a snapshot made by hand)
    error: tuple[float, float] | None = None
    error_form: str = "projection"

    @classmethod
    def of(cls, sample: CycleSample, board_time_s: float | None = None) -> Snapshot:
        """The snapshot of a daemon's `CycleSample` (what the controller used, as it was)."""
        imu = sample.imu
        theta_d, phi_d = sample.target_or_nan
        return cls(state=sample.state, board_time_s=board_time_s,
                   ee_gyro_rad_s=imu.ee_gyro_rad_s, ee_accel_m_s2=imu.ee_accel_m_s2,
                   base_gyro_rad_s=imu.base_gyro_rad_s, base_accel_m_s2=imu.base_accel_m_s2,
                   q_ee_wxyz=sample.q_ee_wxyz, q_base_wxyz=sample.q_base_wxyz,
                   theta_d=float(theta_d), phi_d=float(phi_d), controller=sample.controller,
                   run_mode=sample.run_mode, initialized=sample.initialized,
                   uav_position_m=sample.uav_position_m, uav_quat_wxyz=sample.uav_quat_wxyz,
                   board_time_us=int(sample.telemetry.board_time_us),
                   error=sample.error_or_nan)


# ------------------------------------------------------------------------------------------------
# per-frame messages: as dicts for mcap_ros2's encoder, and hand-written CDR encoders that
# produce the same bytes ~10x faster (tests/aecom checks that both agree byte for byte)
# ------------------------------------------------------------------------------------------------

@dataclass
class _Frame:
    t: int
    snap: Snapshot
    q_b_e: Quat
    p_w_e: Vec3
    q_w_e: Quat
    e_x: float
    e_y: float
    base_offset_m: float
    frames: Frames = DEFAULT_FRAMES


_T_W_B: dict[tuple[Any, ...], Any] = {}


def _t_w_b(pos: Sequence[float], quat: Sequence[float], base_offset_m: float) -> Any:
    """T_W^V T_V^B (4x4) of a UAV pose, remembered for the next frames."""
    key = (*pos, *quat, base_offset_m)
    t = _T_W_B.get(key)
    if t is None:
        if len(_T_W_B) >= 64:  # a flying base: a new pose every frame
            _T_W_B.clear()
        t = _T_W_B[key] = transform_w_v(pos, quat) @ transform_v_b(base_offset_m)
    return t


def frame_of(snap: Snapshot, t_ns: int, arm_length_m: float, base_offset_m: float,
             frames: Frames = DEFAULT_FRAMES) -> _Frame:
    """What every per-frame message of `snap` needs (the recorder's and the live view's): R_B^E
    (the constant-curvature rotation), T_W^E = T_W^V T_V^B T_B^E (eq. 1-2) and the error the
    controller used (or, for a snapshot made by hand, the one of `error_form`)."""
    st = snap.state
    r_b_e = rotation_b_e(st.theta_rad, st.phi_rad)
    # kinematics.ee_pose_world's (T_W^V T_V^B) T_B^E, the same products in the same order (bit
    # for bit), with T_W^V T_V^B kept while the UAV's pose stays (a fixed base: always)
    t_w_e = _t_w_b(snap.uav_position_m, snap.uav_quat_wxyz, base_offset_m) @ homogeneous(
        r_b_e, forward_kinematics(st.theta_rad, st.phi_rad, arm_length_m))
    if snap.error is not None:
        e_x, e_y = snap.error
    elif math.isnan(snap.theta_d) or math.isnan(snap.phi_d):
        e_x = e_y = math.nan
    else:
        e_x, e_y = ERROR_FORMS[snap.error_form](st.theta_rad, st.phi_rad, snap.theta_d,
                                                snap.phi_d)
    return _Frame(t=t_ns, snap=snap, q_b_e=quat_from_rot(r_b_e),
                  p_w_e=(float(t_w_e[0, 3]), float(t_w_e[1, 3]), float(t_w_e[2, 3])),
                  q_w_e=quat_from_rot(t_w_e[:3, :3]), e_x=e_x, e_y=e_y,
                  base_offset_m=base_offset_m, frames=frames)


def _xyzw(q: Sequence[float]) -> tuple[float, float, float, float]:
    return (float(q[1]), float(q[2]), float(q[3]), float(q[0]))


_ZERO9T = (0.0,) * 9
_I32U32 = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_F64 = {n: struct.Struct(f"<{n}d") for n in (7, 9, 12, 37)}


class _Cdr:
    """Little-endian CDR (encapsulation 0x0001), alignment counted after the 4-byte header."""

    __slots__ = ("b",)

    def __init__(self) -> None:
        self.b = bytearray(b"\x00\x01\x00\x00")

    def align(self, n: int) -> None:
        pad = -(len(self.b) - 4) % n
        if pad:
            self.b += bytes(pad)

    def string(self, s: str) -> None:
        d = s.encode("utf-8")
        self.align(4)
        self.b += _U32.pack(len(d) + 1)
        self.b += d
        self.b += b"\x00"

    def header(self, t_ns: int, frame: str) -> None:
        self.align(4)
        self.b += _I32U32.pack(t_ns // 1_000_000_000, t_ns % 1_000_000_000)
        self.string(frame)

    def f64(self, vals: Sequence[float]) -> None:
        self.align(8)
        self.b += _F64[len(vals)].pack(*vals)


def _imu_values(f: _Frame, base: bool) -> tuple[str, Quat, Vec3, Vec3]:
    s = f.snap
    if base:
        return f.frames.imu_base, s.q_base_wxyz, s.base_gyro_rad_s, s.base_accel_m_s2
    return f.frames.imu_ee, s.q_ee_wxyz, s.ee_gyro_rad_s, s.ee_accel_m_s2


def _imu_dict(f: _Frame, base: bool) -> dict[str, Any]:
    frame, q, g, a = _imu_values(f, base)
    return {"header": {"stamp": stamp(f.t), "frame_id": frame}, "orientation": _quat_msg(q),
            "orientation_covariance": _ZERO9, "angular_velocity": _vec_msg(g),
            "angular_velocity_covariance": _ZERO9, "linear_acceleration": _vec_msg(a),
            "linear_acceleration_covariance": _ZERO9}


def _imu_cdr(f: _Frame, base: bool) -> bytes:
    frame, q, g, a = _imu_values(f, base)
    c = _Cdr()
    c.header(f.t, frame)
    c.f64((*_xyzw(q), *_ZERO9T, *g, *_ZERO9T, *a, *_ZERO9T))
    return bytes(c.b)


def _pose_cdr(t_ns: int, frame: str, p: Sequence[float], q: Sequence[float]) -> bytes:
    c = _Cdr()
    c.header(t_ns, frame)
    c.f64((float(p[0]), float(p[1]), float(p[2]), *_xyzw(q)))
    return bytes(c.b)


_Edge = tuple[str, str, Sequence[float], Quat]


def _tf_list(f: _Frame) -> list[_Edge]:
    """The moving transforms (/tf, every frame): W -> V (the UAV's pose) and B -> E."""
    s, n = f.snap, f.frames
    return [(n.world, n.uav, s.uav_position_m, s.uav_quat_wxyz),
            (n.base, n.ee, s.state.ee_pos_b_m, f.q_b_e)]


def static_tf_list(base_offset_m: float, frames: Frames = DEFAULT_FRAMES) -> list[_Edge]:
    """The static transforms (/tf_static, once): V -> B (R_V^B = Rx(pi), t_V^B = [0, 0, -d]),
    E -> the EE IMU (Rx(pi)), V -> the base IMU (identity)."""
    n = frames
    return [(n.uav, n.base, (0.0, 0.0, -base_offset_m), Q_RX_PI),
            (n.ee, n.imu_ee, (0.0, 0.0, 0.0), Q_RX_PI),
            (n.uav, n.imu_base, (0.0, 0.0, 0.0), Q_IDENTITY)]


def _tf_dict(f: _Frame) -> dict[str, Any]:
    return tf_message_dict(f.t, _tf_list(f))


def tf_message_dict(t_ns: int, edges: Sequence[_Edge]) -> dict[str, Any]:
    """A tf2_msgs/TFMessage of (parent, child, translation, [w, x, y, z]) edges."""
    return {"transforms": [_tf(t_ns, a, b, p, q) for a, b, p, q in edges]}


def _tf_cdr(f: _Frame) -> bytes:
    return tf_message_cdr(f.t, _tf_list(f))


def tf_message_cdr(t_ns: int, tfs: Sequence[_Edge]) -> bytes:
    """`tf_message_dict` CDR-encoded (the same bytes as mcap_ros2's encoder)."""
    c = _Cdr()
    c.b += _U32.pack(len(tfs))
    for parent, child, p, q in tfs:
        c.header(t_ns, parent)
        c.string(child)
        c.f64((float(p[0]), float(p[1]), float(p[2]), *_xyzw(q)))
    return bytes(c.b)


def _tendon_dict(f: _Frame) -> dict[str, Any]:
    st, flags = f.snap.state, f.snap.state.status_flags
    return {"header": {"stamp": stamp(f.t), "frame_id": f.frames.base},
            "telemetry_seq": st.telemetry_seq & 0xFFFF_FFFF,
            "board_time_us": f.snap.board_time_us & 0xFFFF_FFFF,
            "torque_nm": list(st.torque_nm), "motor_angle_rad": list(st.motor_angle_rad),
            "motor_velocity_rad_s": list(st.motor_velocity_rad_s),
            "slack": list(slack_bits(flags)),
            "status_flags": flags & 0xFFFF, "fault_flags": st.fault_flags & 0xFFFF,
            "mode": st.mode & 0xFF, "mode_name": _mode_name(st.mode)}


def _mode_name(mode: int) -> str:
    """The mode's name; an unknown value as its number (the schema's string)."""
    name = enum_name(m.Mode, mode)
    return str(mode) if name.startswith("UNKNOWN") else name


_TENDON_MID = struct.Struct("<4BHHB")


def _tendon_cdr(f: _Frame) -> bytes:
    st, flags = f.snap.state, f.snap.state.status_flags
    c = _Cdr()
    c.header(f.t, f.frames.base)
    c.align(4)
    c.b += _U32.pack(st.telemetry_seq & 0xFFFF_FFFF)
    c.b += _U32.pack(f.snap.board_time_us & 0xFFFF_FFFF)
    c.f64((*st.torque_nm, *st.motor_angle_rad, *st.motor_velocity_rad_s))
    # four bools, then uint16 (offset is 4-aligned + 4: already 2-aligned), uint16, uint8
    c.b += _TENDON_MID.pack(*slack_bits(flags), flags & 0xFFFF, st.fault_flags & 0xFFFF,
                            st.mode & 0xFF)
    c.string(_mode_name(st.mode))
    return bytes(c.b)


def _controller_values(f: _Frame) -> tuple[float, ...]:
    st, s = f.snap.state, f.snap
    return (float(st.time_s), float(st.theta_rad), float(st.phi_rad), float(s.theta_d),
            float(s.phi_d), float(f.e_x), float(f.e_y), float(st.ee_roll_rad),
            float(st.ee_pitch_rad))


def _controller_dict(f: _Frame) -> dict[str, Any]:
    v = _controller_values(f)
    s = f.snap
    return {"header": {"stamp": stamp(f.t), "frame_id": f.frames.base}, "time_s": v[0],
            "theta": v[1], "phi": v[2], "theta_d": v[3], "phi_d": v[4], "e_x": v[5],
            "e_y": v[6], "ee_roll": v[7], "ee_pitch": v[8], "controller": s.controller,
            "run_mode": s.run_mode, "initialized": s.initialized}


def _controller_cdr(f: _Frame) -> bytes:
    s = f.snap
    c = _Cdr()
    c.header(f.t, f.frames.base)
    c.f64(_controller_values(f))
    c.string(s.controller)
    c.string(s.run_mode)
    c.b += b"\x01" if s.initialized else b"\x00"
    return bytes(c.b)


_FAST_ENCODERS: list[tuple[str, Callable[[_Frame], bytes]]] = [
    ("/aecom/imu/ee", lambda f: _imu_cdr(f, False)),
    ("/aecom/imu/base", lambda f: _imu_cdr(f, True)),
    ("/aecom/ee_pose", lambda f: _pose_cdr(f.t, f.frames.base, f.snap.state.ee_pos_b_m,
                                           f.q_b_e)),
    ("/aecom/ee_pose_world", lambda f: _pose_cdr(f.t, f.frames.world, f.p_w_e, f.q_w_e)),
    ("/tf", _tf_cdr),
    ("/aecom/tendons", _tendon_cdr),
    ("/aecom/controller", _controller_cdr),
]

_DICT_BUILDERS: list[tuple[str, Callable[[_Frame], dict[str, Any]]]] = [
    ("/aecom/imu/ee", lambda f: _imu_dict(f, False)),
    ("/aecom/imu/base", lambda f: _imu_dict(f, True)),
    ("/aecom/ee_pose", lambda f: _pose_msg(f.t, f.frames.base, f.snap.state.ee_pos_b_m,
                                           f.q_b_e)),
    ("/aecom/ee_pose_world", lambda f: _pose_msg(f.t, f.frames.world, f.p_w_e, f.q_w_e)),
    ("/tf", _tf_dict),
    ("/aecom/tendons", _tendon_dict),
    ("/aecom/controller", _controller_dict),
]


