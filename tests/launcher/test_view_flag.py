"""`tamp up --view` / `--view-save`: the live view's command line, and a view that cannot open is refused first."""

from __future__ import annotations

import argparse
from pathlib import Path

from services.cli import main
from services.launcher import view_argv

REPO = Path(__file__).resolve().parents[2]


def test_the_view_joins_the_episodes_bus_and_saves_where_asked():
    args = argparse.Namespace(view=False, view_save=None)
    assert view_argv(args, "tcp/127.0.0.1:7447", None) is None
    args.view_save = "out.rrd"
    argv = view_argv(args, "tcp/127.0.0.1:7447", None)
    assert argv[-6:] == ["view", "--live", "--connect", "tcp/127.0.0.1:7447", "--save", "out.rrd"]


def test_view_without_a_display_is_refused_before_anything_starts(monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["up", str(REPO / "scenes" / "soup_demo1.json"), "--view"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "tamp up: --view: no display to open the Rerun viewer on; use --view-save OUT.rrd"
