"""The operator GUI, round two: what an operator met on a second session, with several
speakers, in the messages and the numbering; each test failed before its fix."""

from pathlib import Path

import pytest

pytest.importorskip("PySide6")

from labapp.gui import theme
from labapp.gui.app import MainWindow


@pytest.fixture
def window(qtbot, small_setup):
    w = MainWindow(mock=True)
    qtbot.addWidget(w)
    w.setup_view.load_file(small_setup(repetitions=1))
    return w


def run_to_end(qtbot, window):
    window.run_view.start_button.click()
    assert window.run_view.is_running()
    qtbot.waitUntil(lambda: not window.run_view.is_running(), timeout=60_000)


def test_a_second_start_records_a_second_session(qtbot, window, tmp_path):
    first = tmp_path / "first.labapp"
    window.out.setText(str(first))
    run_to_end(qtbot, window)
    second = Path(window.out.text())
    assert first.exists() and second != first and not second.exists()
    assert second.parent == tmp_path and second.name.startswith("session-")
    run_to_end(qtbot, window)
    assert second.exists()
    assert Path(window.out.text()) not in (first, second)


def test_a_refused_start_says_why_on_both_tabs_until_the_name_is_edited(qtbot, window,
                                                                       tmp_path):
    taken = tmp_path / "taken.labapp"
    taken.write_text("")
    window.out.setText(str(taken))
    window.run_view.start_button.click()  # from the Run tab
    assert not window.run_view.is_running()
    said = window.run_view.message.text()
    assert said.startswith(f"session {taken} already exists") and said == window.notice.text()
    assert theme.ERROR in window.run_view.message.styleSheet()
    window.out.setFocus()
    from PySide6.QtTest import QTest
    QTest.keyClicks(window.out, "2")  # the operator edits the name
    assert window.notice.text() == "" and window.run_view.message.text() == ""
