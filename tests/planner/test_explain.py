"""`tamp plan --explain OUT.png`: why each rejected step failed, drawn, and the same as data in --json."""

from __future__ import annotations

import json
from pathlib import Path

from services.cli import main

ROOT = Path(__file__).resolve().parents[2]


def test_demo3_explains_the_ladle_above_the_lifts_range(tmp_path, capsys):
    out = tmp_path / "why.png"
    code = main(["plan", str(ROOT / "scenes/soup_demo3.json"), "--mode", "paper", "--json", "--explain", str(out)])
    assert code == 0
    doc = json.loads(capsys.readouterr().out)
    assert out.stat().st_size > 10_000 and out.read_bytes()[:4] == b"\x89PNG"
    (why,) = doc["explain"]
    assert why["step"] == "gofromto idle loc1 ladle loc1" and why["stage"] == "joint_limit"
    assert why["limit"]["joint"] == "lift" and why["limit"]["needed_m"] > why["limit"]["range_m"][1]
    assert why["target"][2] > 1.4 and why["candidates"], "the ladle's point, and base poses in reach of it"
    best = why["candidates"][0]
    assert 0.0 <= best["extension_m"] <= 0.52, "the best pose reaches it but for the lift"
    assert why["sweep"][-1] == [best["lift_m"], best["extension_m"]]


def test_json_without_explain_has_no_explain_key(capsys):
    assert main(["plan", str(ROOT / "scenes/soup_demo1.json"), "--json"]) == 0
    assert "explain" not in json.loads(capsys.readouterr().out)


def test_an_explain_picture_in_a_missing_folder_is_one_line_exit_2(tmp_path, capsys):
    code = main(["plan", str(ROOT / "scenes/soup_demo1.json"), "--no-motion", "--explain",
                 str(tmp_path / "missing" / "why.png")])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--explain" in err[0] and "no such folder" in err[0]
