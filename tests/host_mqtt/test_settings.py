"""MqttSettings: URL parsing, defaults, clear errors."""

from __future__ import annotations

import ssl

import pytest

from host_daemon.mqtt import MqttBridge, MqttConfigError, MqttSettings, encode_json


def test_defaults_and_topics() -> None:
    s = MqttSettings.from_url("mqtt://broker.local", board_id="b7")
    assert (s.host, s.port, s.tls) == ("broker.local", 1883, False)
    assert s.base == "aecom/b7" and s.identifier == "aecom-host-b7"
    assert s.commands_enabled is False  # read-only by default
    assert (s.state_rate_hz, s.queue_size) == (20.0, 256)
    assert s.availability_topic == "aecom/b7/availability"
    assert s.state_topic == "aecom/b7/state"
    assert s.event_topic("mode") == "aecom/b7/event/mode"
    assert s.command_topic("gains") == "aecom/b7/command/gains"
    assert s.result_topic("gains") == "aecom/b7/command/gains/result"
    assert s.tls_parameters() is None


def test_credentials_from_url_are_decoded_and_never_shown() -> None:
    s = MqttSettings.from_url("mqtts://op%40lab:p%3Ass@10.0.0.2", base_topic="lab/arm")
    assert (s.username, s.password, s.port, s.tls) == ("op@lab", "p:ss", 8883, True)
    assert s.base == "lab/arm"
    assert "p:ss" not in repr(s) and "p:ss" not in s.display_url
    assert s.display_url == "mqtts://op@lab@10.0.0.2:8883"
    tls = s.tls_parameters()
    assert tls is not None and tls.cert_reqs == ssl.CERT_REQUIRED


def test_keywords_override_url() -> None:
    s = MqttSettings.from_url("mqtt://u:old@h:1999", password="new", commands_enabled=True)
    assert (s.username, s.password, s.port, s.commands_enabled) == ("u", "new", 1999, True)


def test_tls_options() -> None:
    s = MqttSettings.from_url(
        "mqtts://h", ca_file="/ca.pem", cert_file="/c.pem", key_file="/k.pem", tls_insecure=True
    )
    tls = s.tls_parameters()
    assert tls is not None
    assert (tls.ca_certs, tls.certfile, tls.keyfile) == ("/ca.pem", "/c.pem", "/k.pem")
    assert tls.cert_reqs == ssl.CERT_NONE


@pytest.mark.parametrize(
    ("url", "kw", "text"),
    [
        ("http://h", {}, "scheme must be mqtt:// or mqtts://"),
        ("h:1883", {}, "scheme must be"),
        ("mqtt://", {}, "no host"),
        ("mqtt://h:99999", {}, "bad MQTT URL"),
        ("mqtt://h:port", {}, "bad MQTT URL"),
        ("mqtt://h/aecom", {}, "no path"),
        ("mqtt://h?x=1", {}, "no path, query or fragment"),
        ("mqtt://h", {"ca_file": "/ca.pem"}, "need TLS"),
        ("mqtt://h", {"tls_insecure": True}, "need TLS"),
        ("mqtts://h", {"key_file": "/k.pem"}, "key_file given without cert_file"),
        ("mqtt://:pw@h", {}, "password needs a username"),
        ("mqtt://h", {"board_id": "a/b"}, "board_id"),
        ("mqtt://h", {"board_id": ""}, "board_id"),
        ("mqtt://h", {"base_topic": "aecom/#"}, "base_topic"),
        ("mqtt://h", {"base_topic": "/aecom"}, "base_topic"),
        ("mqtt://h", {"state_rate_hz": 0}, "state_rate_hz"),
        ("mqtt://h", {"queue_size": 0}, "queue_size"),
        ("mqtt://h", {"keepalive": 0}, "keepalive"),
        ("mqtt://h", {"colour": "red"}, "bad MQTT setting"),
    ],
)
def test_bad_settings_have_clear_errors(url: str, kw: dict[str, object], text: str) -> None:
    with pytest.raises(MqttConfigError, match=None) as info:
        MqttSettings.from_url(url, **kw)
    assert text in str(info.value), str(info.value)


def test_bad_url_error_redacts_password() -> None:
    with pytest.raises(MqttConfigError) as info:
        MqttSettings.from_url("http://u:hunter2@h")
    assert "hunter2" not in str(info.value) and "u:***@h" in str(info.value)


def test_encode_json_handles_numpy_and_nan() -> None:
    np = pytest.importorskip("numpy")
    out = encode_json({"q": np.array([1.0, 0.0]), "n": np.float64(2.5), "bad": [float("inf")]})
    assert out == b'{"q":[1.0,0.0],"n":2.5,"bad":[null]}'


async def test_offer_state_keeps_only_the_latest_copy() -> None:
    bridge = MqttBridge(MqttSettings())
    state = {"a": 1}
    bridge.offer_state(state)
    state["a"] = 2  # the bridge took a copy
    bridge.offer_state({"a": 3})
    assert bridge._latest_state == {"a": 3}
    assert bridge.stats.states_offered == 2
    bridge.offer_event("mode", {"to": "run"})  # not connected: dropped, not raised
    assert bridge.stats.dropped == 1
