"""Config precedence: file < --mode/--connect/--listen < --cfg, and clear errors for bad flags."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from services.bus.config import (
    DEFAULT_ROUTER,
    BusConfigError,
    BusOptions,
    add_bus_arguments,
    build_config,
    options_from_args,
)


def parse(argv: list[str]) -> BusOptions:
    parser = argparse.ArgumentParser()
    add_bus_arguments(parser)
    return options_from_args(parser.parse_args(argv))


def get(conf, key: str):
    return json.loads(conf.get_json(key))


def test_client_defaults_to_local_router_and_no_multicast() -> None:
    conf = build_config(parse([]))
    assert get(conf, "mode") == "client"
    assert get(conf, "connect/endpoints") == [DEFAULT_ROUTER]
    assert get(conf, "scouting/multicast/enabled") is False


def test_flags_override_file_and_cfg_overrides_flags(tmp_path: Path) -> None:
    cfg_file = tmp_path / "z.json5"
    cfg_file.write_text('{ mode: "peer", connect: { endpoints: ["tcp/10.0.0.1:7447"] }, '
                        'listen: { endpoints: ["tcp/127.0.0.1:9000"] } }')
    conf = build_config(parse(["--config", str(cfg_file), "--connect", "tcp/127.0.0.1:7500"]))
    assert get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7500"]   # flag beats file
    assert get(conf, "listen/endpoints") == ["tcp/127.0.0.1:9000"]    # file kept where no flag
    conf = build_config(parse(["--config", str(cfg_file), "--connect", "tcp/127.0.0.1:7500",
                               "--cfg", 'connect/endpoints:["tcp/127.0.0.1:7600"]']))
    assert get(conf, "connect/endpoints") == ["tcp/127.0.0.1:7600"]   # --cfg beats flag


def test_mode_flag_beats_file(tmp_path: Path) -> None:
    cfg_file = tmp_path / "z.json5"
    cfg_file.write_text('{ mode: "peer" }')
    assert get(build_config(parse(["--config", str(cfg_file)])), "mode") == "client"  # flag default
    assert get(build_config(parse(["--config", str(cfg_file), "--mode", "router"])), "mode") == "router"


@pytest.mark.parametrize(("argv", "needle"), [
    (["--cfg", "novalue"], "KEY:VALUE"),
    (["--cfg", "mode:[oops"], "--cfg"),
    (["--cfg", "no/such/key:1"], "--cfg"),
    (["--config", "/does/not/exist.json5"], "no such file"),
])
def test_bad_flags_give_one_clear_error(argv: list[str], needle: str) -> None:
    with pytest.raises(BusConfigError, match=needle):
        build_config(parse(argv))


def test_bad_config_file_names_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")
    with pytest.raises(BusConfigError, match="bad.json5"):
        build_config(parse(["--config", str(bad)]))
