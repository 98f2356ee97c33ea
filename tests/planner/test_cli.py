"""`tamp plan` as a subprocess: exit codes 0/1/2, --json keys, --pddl-dir."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]


def tamp(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "services.cli", "plan", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
        check=False,
    )


def test_solved_json_and_pddl_dir(tmp_path: Path) -> None:
    proc = tamp(
        str(ROOT / "scenes" / "soup_demo1.json"), "--json", "--no-motion", "--pddl-dir", str(tmp_path)
    )
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert {"status", "cost", "plan", "iterations", "constraints", "motions", "reason"} <= set(doc)
    assert (
        doc["status"] == "solved" and doc["cost"] == 7 and doc["plan"][0] == "gofromto idle loc1 ladle loc1"
    )
    assert "(:action do_liquid" in (tmp_path / "domain.pddl").read_text()
    assert "(has_liquid pot)" in (tmp_path / "problem.pddl").read_text()


def test_human_output_one_step_per_line() -> None:
    proc = tamp(str(ROOT / "scenes" / "soup_demo2.json"), "--no-motion")
    assert proc.returncode == 0
    assert proc.stdout.splitlines()[2] == "move ladle loc1 bowl loc1"
    assert len(proc.stdout.splitlines()) == 5


def test_infeasible_exit_1(tmp_path: Path) -> None:
    data = json.loads((ROOT / "scenes" / "soup_demo1.json").read_text())
    data["task"]["goal"] = ["has_powder(bowl)"]
    path = tmp_path / "powder.json"
    path.write_text(json.dumps(data))
    proc = tamp(str(path), "--json", "--no-motion", "--mode", "state_aware")
    assert proc.returncode == 1
    doc = json.loads(proc.stdout)
    assert doc["status"] == "infeasible" and "powder" in doc["reason"]


def test_bad_scene_exit_2_one_line(tmp_path: Path) -> None:
    data = json.loads((ROOT / "scenes" / "soup_demo1.json").read_text())
    data["objects"][0]["properties"]["mass"] = -1
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    proc = tamp(str(path))
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr
    assert "$.objects[0].properties.mass: must be >= 0, got -1" in proc.stderr


def test_missing_file_exit_2() -> None:
    proc = tamp("no/such/scene.json")
    assert proc.returncode == 2 and "cannot read file" in proc.stderr


def test_motion_checked_json_and_plot(tmp_path: Path) -> None:
    png = tmp_path / "plan.png"
    proc = tamp(str(ROOT / "scenes" / "soup_demo3.json"), "--json", "--plot", str(png), "--mode", "paper")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["motion_checked"] and doc["plan"][0] == "gofromto idle loc1 cup loc1"
    assert doc["constraints"] == [["man_disable", "idle", "ladle"]]
    assert len(doc["motions"]) == 7 and doc["motions"][0]["base"], "every step has its motion"
    assert png.read_bytes().startswith(b"\x89PNG")


def test_default_mode_bans_the_failed_action_kind() -> None:
    """Demo 3 in the default (action) mode: the ladle's point is out of reach from anywhere, so every
    gofromto to it is banned - and nothing else (the paper's pair would also forbid moves to it)."""
    proc = tamp(str(ROOT / "scenes" / "soup_demo3.json"), "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["plan"][0] == "gofromto idle loc1 cup loc1" and len(doc["plan"]) == 7
    assert doc["constraints"] == [["banned_reach", "ladle", "loc1"]]
    assert doc["iterations"][0]["plan"][0] == "gofromto idle loc1 ladle loc1"


def test_a_wedged_ladle_is_infeasible_exit_1_with_the_reason() -> None:
    """Issue 19: pushing cannot help when every slide of the ladle hits a block around it."""
    proc = tamp(str(ROOT / "scenes" / "push_ladle_wedged.json"))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "banned_push(stick,loc1,ladle)" in proc.stdout + proc.stderr
    assert "no push makes ladle reachable" in proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr


def test_a_bad_pushable_field_is_exit_2_one_line(tmp_path: Path) -> None:
    data = json.loads((ROOT / "scenes" / "push_ladle_across_island.json").read_text())
    data["objects"][4]["pushable"] = "yes"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    proc = tamp(str(bad))
    assert proc.returncode == 2 and "$.objects[4].pushable" in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_push_noise_out_of_range_is_exit_2_one_line(tmp_path: Path) -> None:
    data = json.loads((ROOT / "scenes" / "push_ladle_across_island.json").read_text())
    data["sim"] = {"push_slip": 1.5}
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    proc = tamp(str(bad))
    assert proc.returncode == 2 and "$.sim.push_slip: must be in 0..1, got 1.5" in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
