"""``skyherd bench --transport``'s bare Zenoh fan-out: a tiny one (2 subscribers in 2 processes, 1 s) gives
every field, ordered positive percentiles and an answer for every tick; its shape is checked up front."""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("zenoh")

from skyherd.errors import ConfigurationError
from skyherd.runtime.transport_bench import FanoutConfig, bare_fanout, distribution
from skyherd.transport.broadcast import SIZE
from skyherd.transport.messages import WHEELS_SIZE

FIELDS = {"p50", "p90", "p99", "max", "samples", "missed_ticks"}


def test_a_tiny_fanout_answers_every_tick_with_ordered_percentiles():
    out = bare_fanout(FanoutConfig(subscribers=2, rate=50.0, duration=1.0))
    out = json.loads(json.dumps(out))  # what --json writes
    assert out["subscribers"] == 2 and out["worker_processes"] == 2 and out["processes"] == 4
    assert out["ticks"] == 50
    assert out["broadcast_bytes"] == SIZE == 104 and out["answer_bytes"] == WHEELS_SIZE == 96
    for name in ("publish_to_answer_ms", "round_trip_ms"):
        d = out[name]
        assert set(d) == FIELDS
        assert 0 < d["p50"] <= d["p90"] <= d["p99"] <= d["max"]
        # every tick the publisher sent came back from both subscribers
        assert d["samples"] == 2 * (out["ticks"] - out["late_ticks"])
        assert d["missed_ticks"] == out["late_ticks"]
    # an answer is received after it is sent
    assert out["round_trip_ms"]["p50"] >= out["publish_to_answer_ms"]["p50"]


def test_the_launch_s_messages_without_its_work_answer_every_tick_after_pose_and_broadcast():
    """The launch pattern: the world's poses (of the sizes given) and observation, the aerial process's
    broadcast, each robot's command once it holds both; its latency from the broadcast's put, so no
    larger than the round trip. A robot answers the newest pair it holds, as a launched robot does: a pose
    of the next tick that overtakes the broadcast skips a tick, and the tick counts as missed."""
    cfg = FanoutConfig(
        subscribers=3,
        rate=50.0,
        duration=1.0,
        pattern="launch",
        pose_bytes=(72, 200, 400),
        observation_bytes=500,
    )
    out = json.loads(json.dumps(bare_fanout(cfg)))
    assert out["pattern"] == "launch" and out["processes"] == 5 and out["ticks"] == 50
    assert out["pose_bytes_mean"] == pytest.approx(224.0) and out["observation_bytes"] == 500
    d = out["publish_to_answer_ms"]
    answered_by_all = out["ticks"] - d["missed_ticks"]
    assert 3 * answered_by_all <= d["samples"] <= 3 * (out["ticks"] - out["late_ticks"])
    assert d["missed_ticks"] >= out["late_ticks"] and answered_by_all >= 0.8 * out["ticks"]
    assert 0 < d["p50"] <= d["p99"] <= d["max"] <= out["round_trip_ms"]["max"]


def test_distribution_in_ms_and_empty():
    d = distribution(np.array([0.001, 0.002, 0.003, 0.010]), missed=3)
    assert d["p50"] == pytest.approx(2.5) and d["max"] == pytest.approx(10.0)
    assert d["samples"] == 4 and d["missed_ticks"] == 3
    assert d["p50"] <= d["p90"] <= d["p99"] <= d["max"]
    empty = distribution(np.array([]), missed=0)
    assert empty["samples"] == 0 and empty["p50"] is None


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"subscribers": 0}, "subscribers"),
        ({"subscribers": 2, "processes": 3}, "processes"),
        ({"rate": 0.0}, "rate"),
        ({"duration": float("nan")}, "duration"),
        ({"pattern": "mesh"}, "pattern"),
        ({"subscribers": 2, "pose_bytes": (100,)}, "pose_bytes"),
    ],
)
def test_bad_shapes_name_the_field(kwargs, field):
    with pytest.raises(ConfigurationError, match=field):
        FanoutConfig(**kwargs)
