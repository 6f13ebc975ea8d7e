"""A real mosquitto broker on a free loopback port, started and stopped by its PID: the one
helper for the tests (tests/host_mqtt), the fault campaign's broker rows and the benchmarks.

    broker = Broker(tmp_dir)                  # anonymous; Broker(tmp, users={"u": "pw"}) for a
    broker.start()                            # password file, tls={...} for a TLS listener
    ... broker.url ...                        # mqtt://127.0.0.1:PORT
    broker.kill(); broker.start()             # an outage: SIGKILL, then back on the same port
    broker.stop()

`MOSQUITTO` is None when the broker is not installed (`apt-get install -y mosquitto`); `start`
then raises FileNotFoundError. It lives in `aecom` (not in tests/) because the campaign, which
may not import the tests, starts brokers too.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path


def find_binary(binary: str) -> str | None:
    """`binary` on PATH or in /usr/sbin, /usr/bin (where Debian puts mosquitto)."""
    return shutil.which(binary) or next(
        (p for p in (f"/usr/sbin/{binary}", f"/usr/bin/{binary}") if os.access(p, os.X_OK)),
        None,
    )


MOSQUITTO = find_binary("mosquitto")
MOSQUITTO_PASSWD = find_binary("mosquitto_passwd")
#: how long `start` waits for the broker to accept connections
START_TIMEOUT_S = 10.0


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def wait_accepting(port: int, proc: subprocess.Popen[bytes],
                   timeout: float = START_TIMEOUT_S) -> None:
    """Returns once 127.0.0.1:port accepts; RuntimeError if the broker exits or times out."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"mosquitto exited with {proc.returncode}")
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.02)
    raise RuntimeError(f"mosquitto did not accept on port {port} within {timeout} s")


@dataclass
class Broker:
    """One mosquitto process; restartable on the same port. Its config, log and password file
    live in `tmp`."""

    tmp: Path
    users: dict[str, str] = field(default_factory=dict)
    port: int = field(default_factory=free_port)
    tls: dict[str, Path] | None = None
    """cafile/certfile/keyfile: the listener speaks TLS only."""
    proc: subprocess.Popen[bytes] | None = None
    starts: int = 0

    @property
    def log_path(self) -> Path:
        return self.tmp / "mosquitto.log"

    @property
    def url(self) -> str:
        return f"mqtt://127.0.0.1:{self.port}"

    def _write_config(self) -> Path:
        lines = [
            f"listener {self.port} 127.0.0.1",
            "persistence false",
            f"log_dest file {self.log_path}",
            "log_type all",
            "connection_messages true",
        ]
        if self.tls:
            lines += [f"{key} {path}" for key, path in self.tls.items()]
        if os.geteuid() == 0:
            lines.append("user root")  # else it drops to 'mosquitto' and cannot read tmp files
        if self.users:
            if MOSQUITTO_PASSWD is None:
                raise FileNotFoundError("mosquitto_passwd is not installed")
            pwfile = self.tmp / "passwd"
            for i, (user, password) in enumerate(self.users.items()):
                args = [MOSQUITTO_PASSWD, "-b"] + (["-c"] if i == 0 else [])
                subprocess.run([*args, str(pwfile), user, password], check=True,
                               capture_output=True)
            lines += ["allow_anonymous false", f"password_file {pwfile}"]
        else:
            lines.append("allow_anonymous true")
        conf = self.tmp / "mosquitto.conf"
        conf.write_text("\n".join(lines) + "\n")
        return conf

    def start(self) -> None:
        """Starts the broker and waits until it accepts (FileNotFoundError if not installed)."""
        if MOSQUITTO is None:
            raise FileNotFoundError("mosquitto is not installed (apt-get install -y mosquitto)")
        if self.proc is not None and self.proc.poll() is None:
            raise RuntimeError("mosquitto is already running")
        conf = self._write_config()
        with (self.tmp / f"mosquitto-{self.starts}.stderr").open("wb") as err:
            self.proc = subprocess.Popen(
                [MOSQUITTO, "-c", str(conf)], stdout=subprocess.DEVNULL, stderr=err
            )
        self.starts += 1
        try:
            wait_accepting(self.port, self.proc)
        except RuntimeError:
            self.kill()
            raise

    def stop(self) -> None:
        """Terminate by PID, then kill."""
        if self.proc is None or self.proc.poll() is not None:
            return
        self.proc.terminate()
        try:
            self.proc.wait(timeout=3)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=3)

    def kill(self) -> None:
        """SIGKILL: the broker vanishes without goodbye."""
        if self.proc is not None and self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGKILL)
            self.proc.wait(timeout=3)

    def log(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""
