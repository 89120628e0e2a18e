"""The stop key: one press is one stop, in any window, through a modal dialog."""

from __future__ import annotations

from PySide6 import QtCore, QtGui, QtWidgets

from widgets.stop_key import STOP_KEY_TEXT, StopKey

ESC = QtCore.Qt.Key.Key_Escape


def _window(qtbot):
    win = QtWidgets.QMainWindow()
    central = QtWidgets.QWidget()
    lay = QtWidgets.QVBoxLayout(central)
    spin = QtWidgets.QDoubleSpinBox()
    edit = QtWidgets.QLineEdit()
    lay.addWidget(spin)
    lay.addWidget(edit)
    win.setCentralWidget(central)
    qtbot.addWidget(win)
    win.show()
    return win, spin, edit


def test_one_press_in_a_nested_widget_is_one_stop_and_other_keys_are_not(qtbot):
    win, spin, edit = _window(qtbot)
    key = StopKey(parent=win)
    got = []
    key.pressed.connect(lambda: got.append(1))
    qtbot.keyClick(spin, ESC)        # propagates spin box -> central -> window
    qtbot.wait(20)
    assert got == [1]
    qtbot.keyClick(edit, ESC)
    qtbot.wait(20)
    assert got == [1, 1]
    qtbot.keyClick(edit, QtCore.Qt.Key.Key_A)
    qtbot.keyPress(edit, ESC)
    qtbot.keyRelease(edit, ESC)
    qtbot.wait(20)
    assert got == [1, 1, 1]          # a press counts; the release and other keys do not
    key.uninstall()
    qtbot.keyClick(edit, ESC)
    qtbot.wait(20)
    assert got == [1, 1, 1]
    assert STOP_KEY_TEXT == "Esc"


def test_a_modal_dialog_does_not_swallow_the_key_and_still_closes_on_it(qtbot):
    win, _spin, _edit = _window(qtbot)
    key = StopKey(parent=win)
    got = []
    key.pressed.connect(lambda: got.append(1))
    dlg = QtWidgets.QDialog(win)
    field = QtWidgets.QLineEdit(dlg)
    dlg.open()                       # window-modal, as the teach dialog opens
    qtbot.waitUntil(dlg.isVisible, timeout=1000)
    field.setFocus()
    qtbot.keyClick(field, ESC)
    qtbot.wait(20)
    assert got == [1]
    assert not dlg.isVisible()       # Esc kept its meaning for the dialog: it closed


def test_auto_repeat_is_not_a_new_press(qtbot):
    win, spin, _edit = _window(qtbot)
    key = StopKey(parent=win)
    got = []
    key.pressed.connect(lambda: got.append(1))
    for repeat in (False, True, True):
        ev = QtGui.QKeyEvent(QtCore.QEvent.Type.KeyPress, ESC,
                             QtCore.Qt.KeyboardModifier.NoModifier, "", repeat)
        QtWidgets.QApplication.sendEvent(spin, ev)
        qtbot.wait(5)
    assert got == [1]

