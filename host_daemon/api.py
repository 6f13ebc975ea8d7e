"""The public API of the host daemon: the one module `aecom` (the tools) may import.

`aecom` runs the daemon's loop in-process for the scenarios and the campaign, reads its
configuration and reuses the kinematics to score runs; everything it needs is re-exported
here, so the daemon's modules can be split and renamed without touching the tools. An
import-linter contract (pyproject.toml, `make lint`) keeps `aecom` out of every other
`host_daemon` module. Add a name here, not an import of a private module, when a tool needs
more.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from host_daemon.config import config_path, dump_toml, liveview_address, load_config, mqtt_url
from host_daemon.control import ArmState, tendon_model_config
from host_daemon.daemon import BoardLatchedError, Daemon
from host_daemon.foxglove import LiveView, parse_address
from host_daemon.kinematics import (
    config_error,
    config_from_tendon_lengths,
    forward_kinematics,
    inverse_kinematics,
    rotation_b_e,
    transform_v_b,
    transform_w_v,
)
from host_daemon.logs import configure_logging
from host_daemon.recording import (
    Recorder,
    ScanResult,
    iter_messages,
    recover,
    resolve_paths,
    run_metadata,
)
from host_daemon.sample import CycleSample
from host_daemon.session import SessionError
from host_daemon.trajectory import DualSwing, Hold, PointToPoint, Swing, Target
from host_daemon.transport import TransportError, open_port
from host_daemon.urlhandlers.peer import ScriptedBoard, telemetry
from host_daemon.urlhandlers.protocol_mem import fresh_url

if TYPE_CHECKING:
    from host_daemon.fc_link import FcLink, attach_fc, fc_url
    from host_daemon.fc_link import open_connection as open_fc_connection
    from host_daemon.integration import attach_mqtt

#: imported on first use (pymavlink takes ~0.6 s to import: a process that does not talk to a
#: flight controller should not pay it, least of all before it answers a lockstep board)
_LAZY = {"FcLink": "FcLink", "attach_fc": "attach_fc", "fc_url": "fc_url",
         "open_fc_connection": "open_connection"}


def __getattr__(name: str) -> Any:
    if name == "attach_mqtt":  # the MQTT bridge (aiomqtt, the command schemas): ~0.15 s
        from host_daemon.integration import attach_mqtt

        return attach_mqtt
    if name in _LAZY:
        from host_daemon import fc_link

        return getattr(fc_link, _LAZY[name])
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "ArmState",
    "BoardLatchedError",
    "CycleSample",
    "Daemon",
    "DualSwing",
    "FcLink",
    "Hold",
    "LiveView",
    "PointToPoint",
    "Recorder",
    "ScanResult",
    "ScriptedBoard",
    "SessionError",
    "Swing",
    "Target",
    "TransportError",
    "attach_fc",
    "attach_mqtt",
    "config_error",
    "config_from_tendon_lengths",
    "config_path",
    "configure_logging",
    "dump_toml",
    "fc_url",
    "forward_kinematics",
    "fresh_url",
    "inverse_kinematics",
    "iter_messages",
    "liveview_address",
    "load_config",
    "mqtt_url",
    "open_fc_connection",
    "open_port",
    "parse_address",
    "recover",
    "resolve_paths",
    "rotation_b_e",
    "run_metadata",
    "telemetry",
    "tendon_model_config",
    "transform_v_b",
    "transform_w_v",
]
