"""`--json` on every command that prints results, and the one exit-2 JSON error line."""

from __future__ import annotations

import json

import pytest

from ksyn_runtime.cli import build_parser
from ksyn_runtime.cli import main as ksyn_main

BROKEN = "tests/data/broken_tasks/unknown_skill.yaml"


def last_json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


@pytest.mark.parametrize("argv", [
    ["validate", BROKEN, "--json"],
    ["show", BROKEN, "--json"],
    ["run", "tests/data/does_not_exist.yaml", "--json"],
    ["log", "info", "tests/data/does_not_exist.mcap", "--json"],
    ["model", "info", "tests/data/does_not_exist.npz", "--json"],
    ["bench", "kmp", "--no-such-flag", "--json"],
    ["hand", "set", "--port", "/dev/null", "--angle", "1,2", "--json"],
    ["monitor", "--connect", "tcp/127.0.0.1:1", "--http", "0.0.0.0:1", "--json"],
])
def test_exit_2_with_json_ends_stdout_with_the_error_line(argv, capsys):
    assert ksyn_main(argv) == 2
    out, err = capsys.readouterr()
    line = last_json(out)
    assert set(line) == {"status", "error", "exit"} and line["status"] == "ERROR" and line["exit"] == 2
    assert line["error"] and err.strip()                  # the human line still goes to stderr


def test_without_json_stdout_stays_clean_on_error(capsys):
    assert ksyn_main(["validate", BROKEN]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "unknown skill 'detcet'" in err


def test_validate_json_reports_every_file(capsys):
    assert ksyn_main(["validate", "tasks/mount_bulb.yaml", BROKEN, "--json"]) == 2
    lines = capsys.readouterr().out.strip().splitlines()
    doc = json.loads(lines[0])
    assert [f["ok"] for f in doc["files"]] == [True, False]
    assert doc["files"][0]["nodes"] == 12
    assert doc["files"][1]["errors"][0]["line"] == 5 and doc["files"][1]["errors"][0]["col"] == 9
    assert "unknown skill" in json.loads(lines[-1])["error"]
    assert ksyn_main(["validate", "tasks/mount_bulb.yaml", "--json"]) == 0
    assert last_json(capsys.readouterr().out) == {"status": "OK", "files": [
        {"file": "tasks/mount_bulb.yaml", "ok": True, "nodes": 12, "included": 2}]}


def test_show_json_is_the_tree_with_parents(capsys):
    assert ksyn_main(["show", "tasks/mount_bulb.yaml", "--json"]) == 0
    doc = last_json(capsys.readouterr().out)
    nodes = doc["nodes"]
    assert doc["task"] == "mount_bulb" and len(nodes) == 12 and nodes[0]["parent"] == -1
    by_name = {n["name"]: n for n in nodes}
    assert nodes[by_name["find bulb"]["parent"]]["name"] == "pick bulb"
    assert by_name["find bulb"]["skill"] == "detect"


def test_sim_demos_json(tmp_path, capsys):
    assert ksyn_main(["sim", "demos", "--out", str(tmp_path), "--objects", "bulb", "--per-object", "1",
                      "--json"]) == 0
    doc = last_json(capsys.readouterr().out)
    assert doc["status"] == "OK" and doc["files"] == len(list(tmp_path.rglob("*.csv"))) > 0


def _leaves(parser, path=()):
    import argparse

    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield path, parser
        return
    for name, sub in subs[0].choices.items():
        yield from _leaves(sub, (*path, name))


#: Commands whose output is not a result to print: a JSON document already, or a server's READY line.
NO_JSON = {("schema",), ("serve",)}


def test_every_command_that_prints_results_takes_json():
    missing = [" ".join(path) for path, p in _leaves(build_parser()) if path not in NO_JSON
               and not any("--json" in a.option_strings for a in p._actions)]
    assert missing == []
