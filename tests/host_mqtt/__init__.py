"""MQTT bridge tests against a real mosquitto broker."""
