"""Undo / redo of a process's settings (the presenter, no display)."""

from __future__ import annotations

from pairs_cl.gui_tk.form import ProcessForm
from pairs_cl.gui_tk.history import History
from pairs_cl.gui_tk.project import OutputSpec, Project
from pairs_cl.presets import preset


def test_undo_redo_of_form_and_output_edits():
    proc = Project.new("p").add_process("piv")
    h = History()
    h.track(proc)
    form = ProcessForm(proc)
    start = proc.to_dict()
    assert not h.can_undo(proc) and not h.undo(proc)
    assert form.set(("final_window",), "16") is None
    h.note(proc)
    after_window = proc.to_dict()
    assert after_window != start
    assert form.set_preset("accurate") is None
    h.note(proc)
    proc.output = OutputSpec("results", 12.5, 0.001)
    h.note(proc)
    assert proc.config == preset("accurate").to_dict() and proc.output.px_per_mm == 12.5
    # back, one edit at a time, to the start
    assert h.undo(proc) and proc.output.px_per_mm is None
    assert proc.config == preset("accurate").to_dict()
    assert h.undo(proc) and proc.to_dict() == after_window
    assert h.undo(proc) and proc.to_dict() == start
    assert not h.undo(proc) and proc.to_dict() == start
    # and forward again
    assert h.redo(proc) and proc.to_dict() == after_window
    assert h.redo(proc) and proc.preset == "accurate"
    assert h.can_redo(proc)
    # a new edit after an undo drops the redo
    assert form.set(("final_iterations",), "3") is None
    h.note(proc)
    assert not h.can_redo(proc) and not h.redo(proc)
    assert proc.config["final_iterations"] == 3
    assert h.undo(proc) and proc.config["final_iterations"] != 3 and proc.preset == "accurate"


def test_a_refused_value_is_no_edit_and_processes_have_their_own_history():
    proj = Project.new("p")
    a, b = proj.add_process("piv"), proj.add_process("piv")
    h = History()
    fa, fb = ProcessForm(a), ProcessForm(b)
    h.track(a)
    h.track(b)
    assert fa.set(("final_window",), "13") is not None  # refused: nothing changed
    assert not h.note(a) and not h.can_undo(a)
    assert fb.set(("final_window",), "16") is None
    assert h.note(b)
    assert not h.can_undo(a) and h.can_undo(b)
    before = a.to_dict()
    assert h.undo(b)
    assert a.to_dict() == before


def test_an_edit_not_noted_yet_is_undone_first_and_the_limit_holds():
    proc = Project.new("p").add_process("piv")
    h = History(limit=3)
    h.track(proc)
    form = ProcessForm(proc)
    start = proc.to_dict()
    assert form.set(("final_window",), "16") is None  # the window forgot to note it
    assert h.undo(proc) and proc.to_dict() == start
    for it in range(1, 6):
        assert form.set(("final_iterations",), str(it)) is None
        h.note(proc)
    n = 0
    while h.undo(proc):
        n += 1
    assert n == 3 and proc.config["final_iterations"] == 2
