"""pyserial URL handlers of this project, so `serial.serial_for_url` stays the one way to open a
link: `mem://NAME` (an in-process connected pair, `protocol_mem`), and whatever
`protocol_<scheme>.py` module is added here.

Importing this package registers it once in `serial.protocol_handler_packages` and adds its
schemes to the port URLs the command lines accept (`protocol.argtypes.port_url`).
`host_daemon.transport` imports it, so the daemon, the conformance checker and anything else
that opens ports through `host_daemon.transport.open_port` know these schemes.

Adding a byte-stream transport: a module `protocol_<scheme>.py` with a `Serial` class (a
`serial.SerialBase` as pyserial's own `serial/urlhandler/protocol_loop.py`) in this package --
nothing else; or in another package, plus one line: `register("that.package")`. See
docs/daemon.md, "Transports".
"""

from __future__ import annotations

import importlib
import pkgutil

import serial

from protocol import argtypes

_PREFIX = "protocol_"


def schemes(package: str) -> tuple[str, ...]:
    """The URL schemes of the `protocol_<scheme>` modules in `package`."""
    mod = importlib.import_module(package)
    return tuple(sorted(info.name[len(_PREFIX):] for info in pkgutil.iter_modules(mod.__path__)
                        if info.name.startswith(_PREFIX)))


def register(package: str) -> tuple[str, ...]:
    """Makes `serial.serial_for_url` (and the CLIs' port validator) know the handlers of
    `package`; idempotent. Returns the schemes it holds."""
    found = schemes(package)
    if package not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(package)
    new = tuple(s for s in found if s not in argtypes.PORT_SCHEMES)
    if new:
        argtypes.PORT_SCHEMES = (*argtypes.PORT_SCHEMES, *new)
    return found


SCHEMES = register(__name__)
