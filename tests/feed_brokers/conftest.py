"""The broker fixtures (``mosquitto``, ``mosquitto_auth``, ``nats_server``) of :mod:`broker_harness`."""

from broker_harness import mosquitto, mosquitto_auth, nats_server

__all__ = ["mosquitto", "mosquitto_auth", "nats_server"]
