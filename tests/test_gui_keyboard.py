"""The operator GUI from the keyboard alone: key events sent to the focused widget (QTest),
as an operator's key presses reach it; no method of a view is called to act."""

import pytest

pytest.importorskip("PySide6")

from PySide6.QtCore import Qt, QTimer
from PySide6.QtTest import QTest
from PySide6.QtWidgets import QApplication, QMessageBox, QPushButton

from labapp.gui.app import MainWindow
from labapp.gui.run_view import PAUSED
from labapp.session.store import SessionStore
from labapp.setup import load_setup

ASK = QMessageBox.question  # the real dialog (the tests' fixture answers Yes for others)
CTRL = Qt.KeyboardModifier.ControlModifier


@pytest.fixture
def window(qtbot, small_setup):
    w = MainWindow(mock=True)
    qtbot.addWidget(w)
    w.setup_view.load_file(small_setup(repetitions=2))
    w.show()
    qtbot.waitExposed(w)
    w.activateWindow()
    qtbot.waitUntil(w.isActiveWindow, timeout=5_000)  # window shortcuts need it active
    return w


def focused():
    return QApplication.focusWidget()


def press(key, modifiers=Qt.KeyboardModifier.NoModifier):
    QTest.keyClick(focused(), key, modifiers)
    QApplication.processEvents()


def tab_to(widget, limit=200):
    """Tab until the widget has the focus (fails if it is never reached)."""
    for _ in range(limit):
        if focused() is widget:
            return
        press(Qt.Key.Key_Tab)
    assert focused() is widget, f"Tab never reached {widget}"


def wait_at(qtbot, view, index, captured=None):
    """Until the worker waits at the point and, given, the tab shows that many captures."""
    qtbot.waitUntil(lambda: view.waiting_at() == index and (
        captured is None or view.progress.value() == captured), timeout=30_000)


def test_a_grid_in_step_mode_is_recorded_with_the_keyboard_alone(qtbot, window, small_setup,
                                                                 tmp_path):
    visit = [p.index for p in load_setup(small_setup(repetitions=2)).grid.visiting_order()]
    out = tmp_path / "keys.labapp"
    window.out.setText(str(out))
    view = window.run_view
    window.setup_view.tree.setFocus()
    press(Qt.Key.Key_Tab, CTRL)  # Set-up -> Run
    assert window.tabs.currentWidget() is view
    tab_to(view.manual)
    press(Qt.Key.Key_Space)  # the focused check box takes Space (it used to capture)
    assert view.manual.isChecked()
    tab_to(view.start_button)
    press(Qt.Key.Key_Return)  # Return presses the focused button
    assert view.is_running()
    wait_at(qtbot, view, visit[0])
    press(Qt.Key.Key_Space)  # capture
    wait_at(qtbot, view, visit[1], captured=2)
    press(Qt.Key.Key_S)  # skip
    wait_at(qtbot, view, visit[2])
    tab_to(view.buttons["Capture"])  # the controls are in the Tab order while they can act
    press(Qt.Key.Key_Return)
    wait_at(qtbot, view, visit[3], captured=4)
    assert not isinstance(focused(), QPushButton) or focused().isEnabled()
    press(Qt.Key.Key_R)  # redo the point just captured
    assert f"Point {visit[2] + 1} will be taken again" in view.message.text()
    press(Qt.Key.Key_Space)
    wait_at(qtbot, view, visit[2], captured=6)  # the redone point comes next
    press(Qt.Key.Key_P)  # pause
    assert view.instruction.text() == PAUSED and view.buttons["Resume"].isEnabled()
    press(Qt.Key.Key_Space)  # no capture while paused
    press(Qt.Key.Key_P)  # resume
    assert view.buttons["Capture"].isEnabled()
    assert view.progress.value() == 6  # Space while paused did not capture
    press(Qt.Key.Key_A)  # abort (the fixture confirms)
    qtbot.waitUntil(lambda: not view.is_running(), timeout=30_000)
    with SessionStore.open(out) as store:
        skipped = [detail for _, kind, detail in store.events() if kind == "skip"]
        kept = sorted({p for p, _ in store.done()})
        redone = [detail for _, kind, detail in store.events() if kind == "redo"]
        status = store.status().status
    assert skipped == [str(visit[1])] and redone == [str(visit[2])]
    assert kept == sorted([visit[0], visit[3]])  # the redone point's windows: superseded
    assert status == "aborted"


def test_every_tab_is_walked_with_tab_and_nothing_traps_the_focus(qtbot, window):
    bar = window.tabs.tabBar()
    for index in range(window.tabs.count()):
        window.tabs.setCurrentIndex(index)
        bar.setFocus()
        reached = set()
        for _ in range(150):
            press(Qt.Key.Key_Tab)
            if focused() is bar:
                break
            reached.add(focused())
        name = window.tabs.tabText(index)
        assert focused() is bar, f"{name}: Tab did not come back to the tab bar"
        page = window.tabs.widget(index)
        assert any(page.isAncestorOf(w) for w in reached), name
    # the set-up tree: from the last row's editor Tab goes on; Ctrl+Tab and Escape get out
    tree = window.setup_view.tree
    window.tabs.setCurrentIndex(0)
    last = next(iter(window.setup_view.params[list(window.setup_view.params)[-1]].items))
    last.setFocus()
    assert tree.isAncestorOf(focused())
    press(Qt.Key.Key_Tab)
    assert not tree.isAncestorOf(focused()) and focused() is not tree
    last.setFocus()
    press(Qt.Key.Key_Escape)
    assert focused() is bar
    last.setFocus()
    press(Qt.Key.Key_Tab, CTRL)
    assert window.tabs.currentIndex() == 1
    press(Qt.Key.Key_PageUp, CTRL)
    assert window.tabs.currentIndex() == 0
    # the Run tab's estimates table: Tab leaves it, Ctrl+Tab changes tabs
    window.tabs.setCurrentIndex(1)
    window.run_view.table.setRowCount(2)
    window.run_view.table.setFocus()
    press(Qt.Key.Key_Tab)
    assert focused() is not window.run_view.table
    window.run_view.table.setFocus()
    press(Qt.Key.Key_Tab, CTRL)
    assert window.tabs.currentIndex() == 2


def back_to(qtbot, window, widget):
    """The window active again after a dialog, the focus on `widget`."""
    window.activateWindow()
    qtbot.waitUntil(window.isActiveWindow, timeout=5_000)
    widget.setFocus()
    qtbot.waitUntil(lambda: focused() is widget, timeout=5_000)


def answer_with(key):
    """Press `key` in the modal dialog about to open."""
    def answer():
        box = QApplication.activeModalWidget()
        if box is None:
            QTimer.singleShot(50, answer)
            return
        QTest.keyClick(box, key)
    QTimer.singleShot(50, answer)


def test_enter_in_the_close_and_abort_dialogs_keeps_the_run_going(qtbot, window, tmp_path,
                                                                  monkeypatch):
    monkeypatch.setattr(QMessageBox, "question", ASK)
    view = window.run_view
    view.manual.setChecked(True)
    window.out.setText(str(tmp_path / "safe.labapp"))
    window.start()
    qtbot.waitUntil(lambda: view.waiting_at() is not None, timeout=30_000)
    answer_with(Qt.Key.Key_Return)
    window.close()
    assert window.isVisible() and view.is_running()
    back_to(qtbot, window, view)
    answer_with(Qt.Key.Key_Return)
    press(Qt.Key.Key_A)
    qtbot.wait(300)
    assert view.is_running() and view.waiting_at() is not None
    back_to(qtbot, window, view.buttons["Abort"])
    answer_with(Qt.Key.Key_Y)  # Yes, said on purpose
    press(Qt.Key.Key_Space)
    qtbot.waitUntil(lambda: not view.is_running(), timeout=30_000)


def test_from_the_tab_bar_one_tab_reaches_the_run_tabs_start(qtbot, window):
    """No invisible stop: the Run view itself takes the focus only when a control under it
    is disabled, never from Tab (an operator pressed Escape, Tab, Return and nothing
    started)."""
    window.tabs.setCurrentWidget(window.run_view)
    press(Qt.Key.Key_Escape)
    assert isinstance(focused(), type(window.tabs.tabBar()))
    press(Qt.Key.Key_Tab)
    assert focused() is window.run_view.start_button
