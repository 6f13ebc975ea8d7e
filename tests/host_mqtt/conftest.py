"""A real mosquitto broker on an ephemeral loopback port, per test (`aecom.mosquitto`)."""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from aecom.mosquitto import MOSQUITTO, MOSQUITTO_PASSWD, Broker, free_port

requires_mosquitto = pytest.mark.skipif(
    MOSQUITTO is None, reason="mosquitto not installed (apt-get install -y mosquitto)"
)

__all__ = ["MOSQUITTO", "MOSQUITTO_PASSWD", "USERS", "Broker", "free_port", "make_certs"]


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
