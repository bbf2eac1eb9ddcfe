"""How every Zenoh key expression of the system is spelled: `skyservo/<vehicle>/<key>`.

The topics, what they carry and who may touch them are one table in common/topics.py; here are
their full key expressions and the two keys every service has besides them (stats, liveliness).
"""
from __future__ import annotations

from common.topics import TOPICS

ROOT = "skyservo"


def key(vehicle: str, topic: str) -> str:
    if topic not in TOPICS:
        raise KeyError(f"unknown topic {topic!r}; known: {sorted(TOPICS)}")
    return f"{ROOT}/{vehicle}/{TOPICS[topic].key}"


def stats(vehicle: str, service: str) -> str:
    """Queryable of every service: its counters and stage timings."""
    return f"{ROOT}/{vehicle}/{service}/stats"


def alive(vehicle: str, service: str) -> str:
    return f"{ROOT}/{vehicle}/alive/{service}"


def alive_prefix(vehicle: str) -> str:
    return f"{ROOT}/{vehicle}/alive/*"
