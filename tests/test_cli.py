"""services/cli.py: the COMMANDS table names, for every sub-command, the module that registers it."""

from __future__ import annotations

import argparse
import importlib

from services import cli


def _registered(module_name: str) -> set[str]:
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command")
    importlib.import_module(module_name).register(sub)
    return set(sub.choices)


def test_every_command_module_registers_exactly_the_commands_listed_for_it():
    for module_name in cli.COMMAND_MODULES:
        listed = {command for command, owner in cli.COMMANDS.items() if owner == module_name}
        assert _registered(module_name) == listed, module_name


def test_a_sub_command_parses_with_only_its_module():
    args = cli.build_parser(["plan", "scenes/soup_demo1.json"]).parse_args(["plan", "scenes/soup_demo1.json"])
    assert args.command == "plan"
    assert set(cli.build_parser(["--help"])._subparsers._group_actions[0].choices) == set(cli.COMMANDS)
