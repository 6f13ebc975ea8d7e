"""The recorder lives in the daemon (`host_daemon.recording`: a daemon on a real board records
too); this name stays for aecom's tools and older imports."""

from host_daemon.recording import *  # noqa: F403
from host_daemon.ros2msgs import (  # noqa: F401  (the tests' encoders)
    _DICT_BUILDERS,
    _FAST_ENCODERS,
    _Frame,
)
