"""The project model: versioned JSON, full configurations, processes, relative paths."""

from __future__ import annotations

import json
import shutil

import pytest

from pairs_cl.config import PIVConfig
from pairs_cl.errors import ConfigError
from pairs_cl.gui_tk.project import PROJECT_VERSION, Project, Workspace
from pairs_cl.presets import preset


def _project(tmp_path):
    proj = Project.new("jet")
    bg = proj.add_process("background")
    bg.input.folder = str(tmp_path / "data" / "images")
    bg.output.folder = str(tmp_path / "bg")
    piv = proj.add_process("piv", name="PIV 1", config=preset("accurate").to_dict(),
                           preset="accurate")
    piv.input.folder = str(tmp_path / "data" / "images")
    piv.output.folder = str(tmp_path / "results")
    piv.background = bg.name
    return proj


def test_round_trip_keeps_the_full_configuration(tmp_path):
    proj = _project(tmp_path)
    path = proj.save(tmp_path / "proj" / "jet.pairs.json")
    data = json.loads(path.read_text())
    assert data["format"] == "pairs-cl-project" and data["version"] == PROJECT_VERSION
    piv = data["processes"][1]
    # the engine's own serialisation, complete (schema_version included)
    assert piv["config"] == preset("accurate").to_dict()
    assert PIVConfig.from_dict(piv["config"]) == preset("accurate")
    again = Project.load(path)
    assert again.to_dict() == proj.to_dict()
    assert not again.modified
    again.process("PIV 1").config["validation"]["threshold"] = 3.0
    assert again.modified


def test_paths_are_relative_and_a_moved_folder_still_loads(tmp_path):
    root = tmp_path / "a"
    proj = _project(root)
    proj.save(root / "jet.pairs.json")
    text = (root / "jet.pairs.json").read_text()
    assert str(root) not in text  # nothing absolute inside the project folder
    assert json.loads(text)["processes"][1]["input"]["folder"] == "data/images"
    shutil.move(str(root), str(tmp_path / "b"))
    moved = Project.load(tmp_path / "b" / "jet.pairs.json")
    assert moved.process("PIV 1").input.folder == str(tmp_path / "b" / "data" / "images")
    assert moved.process("PIV 1").output.folder == str(tmp_path / "b" / "results")


def test_copy_rename_disable_remove(tmp_path):
    proj = _project(tmp_path)
    c = proj.copy_process("PIV 1")
    assert c.name == "PIV 1 copy" and c.config == proj.process("PIV 1").config
    assert c.config is not proj.process("PIV 1").config
    assert [p.name for p in proj.processes] == ["Minimum background", "PIV 1", "PIV 1 copy"]
    proj.rename_process("Minimum background", "bg")
    assert proj.process("PIV 1").background == "bg"  # references follow the rename
    with pytest.raises(ConfigError, match="already has a process 'PIV 1'"):
        proj.rename_process("bg", "PIV 1")
    proj.set_enabled("PIV 1 copy", False)
    proj.save(tmp_path / "p.json")
    assert Project.load(tmp_path / "p.json").process("PIV 1 copy").enabled is False
    proj.remove_process("PIV 1 copy")
    with pytest.raises(ConfigError, match="has no process 'PIV 1 copy'"):
        proj.process("PIV 1 copy")
    assert proj.add_process("piv").name == "2C PIV"
    assert proj.add_process("piv").name == "2C PIV (2)"
    assert proj.add_process("calibration").kind_name == "Calibration"


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.update(version=99), "project version 99"),
    (lambda d: d.pop("format"), "not a pairs-cl project"),
    (lambda d: d["processes"][1]["config"]["passes"][0].update(window=13),
     "PassConfig.window sizes must be even numbers"),
    (lambda d: d["processes"][1].update(kind="tomographic"), "process kind must be one of"),
    (lambda d: d["processes"][1].update(colour="red"), "has no field"),
    (lambda d: d["processes"][0].update(name="PIV 1"), "two processes named 'PIV 1'"),
])
def test_bad_files_are_refused_with_a_readable_message(tmp_path, edit, message):
    path = _project(tmp_path).save(tmp_path / "p.json")
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match=message) as info:
        Project.load(path)
    assert str(path) in str(info.value)


def test_not_json_and_missing(tmp_path):
    (tmp_path / "x.json").write_text("{nope")
    with pytest.raises(ConfigError, match="not valid JSON"):
        Project.load(tmp_path / "x.json")
    with pytest.raises(ConfigError, match="no project file"):
        Project.load(tmp_path / "none.json")


def test_workspace_holds_several_projects(tmp_path):
    a = _project(tmp_path)
    a.save(tmp_path / "a.json")
    b = Project.new("other")
    b.save(tmp_path / "b.json")
    ws = Workspace()
    ws.open(tmp_path / "a.json")
    ws.open(tmp_path / "b.json")
    assert [p.name for p in ws.projects] == ["jet", "other"]
    with pytest.raises(ConfigError, match="already open"):
        ws.open(tmp_path / "a.json")


def test_autosave_and_recovery(tmp_path):
    from pairs_cl.gui_tk import autosave

    folder = tmp_path / "autosave"
    saved = _project(tmp_path)
    saved.save(tmp_path / "jet.json")
    assert autosave.autosave([saved], folder) == []  # nothing unsaved
    saved.process("PIV 1").config["validation"]["threshold"] = 3.0
    fresh = Project.new("new one")
    fresh.add_process("piv")
    assert len(autosave.autosave([saved, fresh], folder)) == 2
    projects, problems = autosave.recover(folder)
    assert not problems
    by_name = {p.name: p for p in projects}
    jet = by_name["jet"]
    assert jet.path == tmp_path / "jet.json" and jet.modified
    assert jet.process("PIV 1").config == saved.process("PIV 1").config
    assert by_name["new one"].path is None
    (folder / "broken.json").write_text("{")
    assert len(autosave.recover(folder)[1]) == 1
    autosave.clear(folder)
    assert autosave.recover(folder) == ([], [])
