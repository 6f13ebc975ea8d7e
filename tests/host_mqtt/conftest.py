"""A real mosquitto broker on an ephemeral loopback port, per test."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest


def _find(binary: str) -> str | None:
    return shutil.which(binary) or next(
        (p for p in (f"/usr/sbin/{binary}", f"/usr/bin/{binary}") if os.access(p, os.X_OK)),
        None,
    )


MOSQUITTO = _find("mosquitto")
MOSQUITTO_PASSWD = _find("mosquitto_passwd")

requires_mosquitto = pytest.mark.skipif(
    MOSQUITTO is None, reason="mosquitto not installed (apt-get install -y mosquitto)"
)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def _wait_accepting(port: int, proc: subprocess.Popen[bytes], timeout: float = 10.0) -> None:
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
    """One mosquitto process; restartable on the same port."""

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
            assert MOSQUITTO_PASSWD is not None, "mosquitto_passwd not installed"
            pwfile = self.tmp / "passwd"
            for i, (user, password) in enumerate(self.users.items()):
                args = [MOSQUITTO_PASSWD, "-b"] + (["-c"] if i == 0 else [])
                subprocess.run([*args, str(pwfile), user, password], check=True)
            lines += ["allow_anonymous false", f"password_file {pwfile}"]
        else:
            lines.append("allow_anonymous true")
        conf = self.tmp / "mosquitto.conf"
        conf.write_text("\n".join(lines) + "\n")
        return conf

    def start(self) -> None:
        assert MOSQUITTO is not None
        assert self.proc is None or self.proc.poll() is not None, "already running"
        conf = self._write_config()
        with (self.tmp / f"mosquitto-{self.starts}.stderr").open("wb") as err:
            self.proc = subprocess.Popen(
                [MOSQUITTO, "-c", str(conf)], stdout=subprocess.DEVNULL, stderr=err
            )
        self.starts += 1
        _wait_accepting(self.port, self.proc)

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


def _broker(tmp_path: Path, **kw: Any) -> Iterator[Broker]:
    if MOSQUITTO is None:
        pytest.skip("mosquitto not installed (apt-get install -y mosquitto)")
    broker = Broker(tmp_path, **kw)
    broker.start()
    try:
        yield broker
    finally:
        broker.stop()


def make_certs(d: Path) -> dict[str, Path]:
    """A throw-away CA and a server certificate for 127.0.0.1 (openssl CLI)."""
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]

    def run(*args: str) -> None:
        subprocess.run(["openssl", *args], check=True, capture_output=True)

    run("req", "-x509", *ec, "-days", "1", "-subj", "/CN=aecom-test-ca",
        "-keyout", str(d / "ca.key"), "-out", str(d / "ca.crt"))  # fmt: skip
    run("req", *ec, "-subj", "/CN=127.0.0.1", "-keyout", str(d / "server.key"),
        "-out", str(d / "server.csr"))  # fmt: skip
    (d / "san.ext").write_text("subjectAltName=IP:127.0.0.1\n")
    run("x509", "-req", "-in", str(d / "server.csr"), "-CA", str(d / "ca.crt"),
        "-CAkey", str(d / "ca.key"), "-CAcreateserial", "-days", "1",
        "-extfile", str(d / "san.ext"), "-out", str(d / "server.crt"))  # fmt: skip
    return {"cafile": d / "ca.crt", "certfile": d / "server.crt", "keyfile": d / "server.key"}


@pytest.fixture
def broker(tmp_path: Path) -> Iterator[Broker]:
    """Anonymous broker."""
    yield from _broker(tmp_path)


USERS = {"daemon": "s3cret-daemon", "observer": "s3cret-observer"}


@pytest.fixture
def auth_broker(tmp_path: Path) -> Iterator[Broker]:
    """Broker with a password file and anonymous access off."""
    if MOSQUITTO_PASSWD is None:
        pytest.skip("mosquitto_passwd not installed")
    yield from _broker(tmp_path, users=dict(USERS))


@pytest.fixture
def tls_broker(tmp_path: Path) -> Iterator[Broker]:
    """Broker whose only listener is TLS, with a certificate from a test CA."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl CLI not installed")
    yield from _broker(tmp_path, tls=make_certs(tmp_path))
