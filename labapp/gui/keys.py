"""The window from the keyboard: no widget keeps the focus, every tab is reachable.

Tab and Shift+Tab walk every control of the tab shown and come back to the tab bar;
Ctrl+Tab / Ctrl+Shift+Tab and Ctrl+PgDown / Ctrl+PgUp change tabs wherever the focus is (an
editor or a table would otherwise keep them); Escape puts the focus on the tab bar; Return
and Enter press the focused button, as Space does.
"""

from __future__ import annotations

from typing import Any

from pyqtgraph.parametertree import ParameterTree
from PySide6.QtCore import Qt
from PySide6.QtGui import QKeySequence, QShortcut
from PySide6.QtWidgets import QAbstractItemView, QPushButton, QTabWidget, QWidget

TAB_KEYS = {+1: ("Ctrl+Tab", "Ctrl+PgDown"), -1: ("Ctrl+Shift+Tab", "Ctrl+Backtab",
                                                  "Ctrl+PgUp")}


class LeavingParameterTree(ParameterTree):
    """A parameter tree whose Tab, past its last row (Shift+Tab: before its first), goes on
    to the next control of the window instead of staying in the row's editor."""

    def focusNextPrevChild(self, forward: bool) -> bool:
        """Tab on the tree itself goes to its first row's editor (then row by row)."""
        if forward and self.hasFocus():
            first = self.nextFocusableChild(self.invisibleRootItem())
            if first is not None:
                first.setFocus()
                self.setCurrentItem(first)
                return True
        return super().focusNextPrevChild(forward)

    def focusNext(self, item: Any, forward: bool = True) -> None:
        while item.parent() is not None:
            following = self.nextFocusableChild(item.parent(), item, forward=forward)
            if following is not None:
                following.setFocus()
                self.setCurrentItem(following)
                return
            item = item.parent()
        self.clearSelection()
        self._leave(forward)

    def _leave(self, forward: bool) -> None:
        """The focus to the window's next control outside the tree (its rows' editors are
        in Qt's focus chain after the tree itself)."""
        widget: QWidget | None = self
        for _ in range(1000):  # the chain is a ring: at most once round
            if widget is None:
                return
            widget = widget.nextInFocusChain() if forward else widget.previousInFocusChain()
            if widget is None or widget is self:
                return
            if (not self.isAncestorOf(widget) and widget.isVisible() and widget.isEnabled()
                    and widget.focusPolicy() & Qt.FocusPolicy.TabFocus):
                widget.setFocus(Qt.FocusReason.TabFocusReason if forward
                                else Qt.FocusReason.BacktabFocusReason)
                return


def install(window: QWidget, tabs: QTabWidget) -> None:
    """The window's keys (call once its widgets exist)."""
    for step, keys in TAB_KEYS.items():
        for key in keys:
            shortcut = QShortcut(QKeySequence(key), window)
            shortcut.setContext(Qt.ShortcutContext.WindowShortcut)
            shortcut.activated.connect(lambda step=step: _turn(tabs, step))
    escape = QShortcut(QKeySequence(Qt.Key.Key_Escape), window)
    escape.activated.connect(lambda: tabs.tabBar().setFocus(Qt.FocusReason.ShortcutFocusReason))
    for button in window.findChildren(QPushButton):
        button.setAutoDefault(True)  # Return and Enter press it (outside dialogs too)
    for view in window.findChildren(QAbstractItemView):
        view.setTabKeyNavigation(False)  # Tab leaves a table; the arrows walk its cells


def _turn(tabs: QTabWidget, step: int) -> None:
    """The next (step 1) or previous (-1) tab, round; the focus goes with it."""
    tabs.setCurrentIndex((tabs.currentIndex() + step) % tabs.count())
    tabs.tabBar().setFocus(Qt.FocusReason.ShortcutFocusReason)
