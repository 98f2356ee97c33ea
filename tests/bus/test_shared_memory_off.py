"""Zenoh's shared memory is off on every session the bus opens: a large message must not be lost.

Zenoh 1.x moves each payload of 3072 bytes or more between processes of one host through shared memory
(``transport/shared_memory/transport_optimization``); a receiver that maps such a chunk after its
sender's watchdog reclaimed it drops the message, logging it only at debug level (eclipse-zenoh/zenoh#2628).
The spilled-pot episode's PlanMsg (6.5 kB) was lost that way in about one run of five under stress-ng: in
each lost run the recorder's zenoh log says "Error receiving SHM buffer: Buffer is invalidated", in no
other (benchmarks/results/issue21/session10.txt). A three-process test with a stalled subscriber did not
lose a message here, so the property is checked on the configuration every service and router is built from.
"""

from __future__ import annotations

from services.bus.config import BusOptions, build_config
from services.bus.router import router_config


def test_every_client_and_router_config_has_shared_memory_off() -> None:
    client = build_config(BusOptions(connect=["tcp/127.0.0.1:7447"]))
    router = router_config(["tcp/127.0.0.1:7447"])
    assert client.get_json("transport/shared_memory/enabled") == "false"
    assert router.get_json("transport/shared_memory/enabled") == "false"


def test_a_user_can_turn_it_back_on_with_cfg() -> None:
    conf = build_config(BusOptions(connect=["tcp/127.0.0.1:7447"], cfg=["transport/shared_memory/enabled:true"]))
    assert conf.get_json("transport/shared_memory/enabled") == "true"
