"""Pick panel: Pick, Pick all and Measure buttons per model, the step list, the current
step and place slot, cycle time, Stop.

The panel only shows and asks; ``app`` (``app/pick_wiring.py``) runs the sequence and
calls :meth:`PickPanel.step_started`, :meth:`step_finished`, :meth:`set_cycle_time`
and :meth:`show_result`.
"""

from __future__ import annotations

from PySide6 import QtCore, QtGui, QtWidgets

from widgets.icons import icon

__all__ = ["PickPanel"]

_MARK = {"done": "✓", "failed": "✗", "stopped": "■", "running": "▶", "": " "}
_COLOUR = {"done": "#2e7d32", "failed": "#c62828", "stopped": "#ef6c00", "running": "#1565c0",
           "": "#555555"}
_LEVEL_STYLE = {"info": "color:#2e7d32;", "warning": "color:#ef6c00;",
                "error": "color:#c62828; font-weight:bold;"}


class PickPanel(QtWidgets.QGroupBox):
    """Pick buttons per model, the current step highlighted, cycle time, Stop.

    Parameters
    ----------
    steps : sequence of str
        The pick's step names, in order.
    parent : QWidget, optional

    Signals
    -------
    pick_requested(str), pick_all_requested(str), measure_requested(str)
        The model's name.
    stop_requested()
    reset_slots_requested()
        The operator emptied the place pattern.
    """

    pick_requested = QtCore.Signal(str)
    pick_all_requested = QtCore.Signal(str)
    measure_requested = QtCore.Signal(str)
    stop_requested = QtCore.Signal()
    reset_slots_requested = QtCore.Signal()

    def __init__(self, *, steps=(), parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__("Pick and place", parent)
        self._names: tuple[str, ...] = ()
        self._running = False
        self._enabled_reason = ""
        self.pick_buttons: dict[str, QtWidgets.QPushButton] = {}
        self.measure_buttons: dict[str, QtWidgets.QPushButton] = {}
        self.pick_all_buttons: dict[str, QtWidgets.QPushButton] = {}
        self.step_label = QtWidgets.QLabel("step –")
        self.step_label.setObjectName("pick_step")
        self.slot_label = QtWidgets.QLabel("slot –")
        self.slot_label.setObjectName("pick_slot")
        self.reset_slots_button = QtWidgets.QPushButton("Reset slots")
        self.reset_slots_button.setObjectName("pick_reset_slots")
        self.reset_slots_button.setToolTip("The place pattern has been emptied: start again "
                                           "at its first slot")
        self.reset_slots_button.clicked.connect(self.reset_slots_requested)
        self.empty_label = QtWidgets.QLabel("no models: teach one first")
        self.empty_label.setObjectName("pick_no_models")
        self.rows_box = QtWidgets.QWidget()

        self.step_list = QtWidgets.QListWidget()
        self.step_list.setObjectName("pick_steps")
        self.step_list.setSelectionMode(QtWidgets.QAbstractItemView.SelectionMode.NoSelection)
        self.step_list.setMinimumHeight(120)
        self.cycle_label = QtWidgets.QLabel("cycle –")
        self.cycle_label.setObjectName("pick_cycle_time")
        self.status_label = QtWidgets.QLabel("idle")
        self.status_label.setObjectName("pick_status")
        self.status_label.setWordWrap(True)
        self.status_label.setTextInteractionFlags(
            QtCore.Qt.TextInteractionFlag.TextSelectableByMouse)
        self.stop_button = QtWidgets.QPushButton("Stop")
        self.stop_button.setObjectName("pick_stop")
        self.stop_button.setToolTip("Abort the cycle at once: the robot stops; the gripper "
                                    "holds or opens as the settings say (pick.on_stop)")
        self.stop_button.setStyleSheet(
            "QPushButton { background:#b71c1c; color:white; font-weight:bold; }")
        self.stop_button.setIcon(icon("stop"))
        self.stop_button.clicked.connect(self.stop_requested)
        head = QtWidgets.QHBoxLayout()
        head.addWidget(self.cycle_label, 1)
        head.addWidget(self.stop_button)
        lay = QtWidgets.QVBoxLayout(self)
        lay.addWidget(self.empty_label)
        lay.addWidget(self.rows_box)
        self._layout = lay
        lay.addWidget(self.step_list, 1)
        lay.addLayout(head)
        where = QtWidgets.QHBoxLayout()
        where.addWidget(self.step_label, 1)
        where.addWidget(self.slot_label, 1)
        where.addWidget(self.reset_slots_button)
        lay.addLayout(where)
        lay.addWidget(self.status_label)
        self.set_steps(steps)

    # --- models -------------------------------------------------------------------------
    def set_models(self, names) -> None:
        """One row per model name: [name] [Pick] [Pick all] [Measure]."""
        names = tuple(str(n) for n in names)
        if names == self._names:
            return
        box = QtWidgets.QWidget()
        grid = QtWidgets.QGridLayout(box)
        grid.setContentsMargins(0, 0, 0, 0)
        grid.setColumnStretch(0, 1)
        self._layout.replaceWidget(self.rows_box, box)
        self.rows_box.deleteLater()
        self.rows_box = box
        self.pick_buttons, self.measure_buttons, self.pick_all_buttons = {}, {}, {}
        self._names = names
        self.empty_label.setVisible(not names)
        for row, name in enumerate(names, start=1):
            label = QtWidgets.QLabel(name)
            pick = QtWidgets.QPushButton("Pick")
            pick.setObjectName(f"pick_{name}")
            pick.setToolTip(f"Identify {name}, measure it from two views, pick it and place it")
            pick.clicked.connect(lambda _=False, n=name: self.pick_requested.emit(n))
            meas = QtWidgets.QPushButton("Measure")
            meas.setObjectName(f"measure_{name}")
            meas.setToolTip(f"Only the two views and the 3-D position of {name}, then back")
            meas.clicked.connect(lambda _=False, n=name: self.measure_requested.emit(n))
            every = QtWidgets.QPushButton("Pick all")
            every.setObjectName(f"pick_all_{name}")
            every.setToolTip(f"Pick every {name} in view, nearest first, into the place "
                             "pattern's next free slots, until none is left")
            every.clicked.connect(lambda _=False, n=name: self.pick_all_requested.emit(n))
            grid.addWidget(label, row, 0)
            grid.addWidget(pick, row, 1)
            grid.addWidget(every, row, 2)
            grid.addWidget(meas, row, 3)
            self.pick_buttons[name], self.measure_buttons[name] = pick, meas
            self.pick_all_buttons[name] = every
        self._update_buttons()

    def set_available(self, reason: str = "") -> None:
        """Enable the buttons ("" ) or disable them with a reason shown as tooltip."""
        self._enabled_reason = reason
        self._update_buttons()

    def show_stop_key(self, key: str) -> None:
        """Name the key that stops from anywhere (``app`` wires it) on the button."""
        self.stop_button.setText(f"Stop  ({key})")
        self.stop_button.setToolTip(f"{self.stop_button.toolTip()} ({key}, from any window "
                                    "of the console)")

    def set_running(self, running: bool) -> None:
        self._running = bool(running)
        self._update_buttons()

    def _update_buttons(self) -> None:
        on = not self._running and not self._enabled_reason
        self.reset_slots_button.setEnabled(not self._running)
        for b in (*self.pick_buttons.values(), *self.measure_buttons.values(),
                  *self.pick_all_buttons.values()):
            b.setEnabled(on)
            if self._enabled_reason:
                b.setToolTip(self._enabled_reason)

    # --- steps --------------------------------------------------------------------------
    def set_steps(self, steps) -> None:
        """Show these step names, none started yet."""
        self.step_list.clear()
        for name in steps:
            item = QtWidgets.QListWidgetItem(f"  {name}")
            item.setData(QtCore.Qt.ItemDataRole.UserRole, name)
            self.step_list.addItem(item)
        self._states = {str(n): "" for n in steps}

    def _item(self, name: str) -> QtWidgets.QListWidgetItem | None:
        for i in range(self.step_list.count()):
            it = self.step_list.item(i)
            if it.data(QtCore.Qt.ItemDataRole.UserRole) == name:
                return it
        return None

    def _paint(self, name: str, state: str, detail: str = "") -> None:
        it = self._item(name)
        if it is None:
            return
        self._states[name] = state
        it.setText(f"{_MARK[state]} {name}")
        it.setForeground(QtGui.QBrush(QtGui.QColor(_COLOUR[state])))
        font = it.font()
        font.setBold(state == "running")
        it.setFont(font)
        it.setBackground(QtGui.QBrush(QtGui.QColor("#fff59d" if state == "running" else
                                                   "#ffcdd2" if state == "failed" else
                                                   "transparent")))
        it.setToolTip(detail)
        if state == "running":
            self.step_list.scrollToItem(it)

    def step_state(self, name: str) -> str:
        """``""`` (not reached), ``running``, ``done``, ``failed`` or ``stopped``."""
        return self._states.get(name, "")

    @property
    def current_step(self) -> str:
        return next((n for n, s in self._states.items() if s == "running"), "")

    def cycle_started(self, kind: str, model: str, steps) -> None:
        self.set_steps(steps)
        self.set_running(True)
        self.cycle_label.setText("cycle 0.0 s")
        self.show_result("info", f"{kind} of {model} running")

    def step_started(self, name: str) -> None:
        self._paint(name, "running")
        self.step_label.setText(f"step {name}")

    def set_slot(self, text: str) -> None:
        """Where the object goes: the place pattern's slot ("slot 2 of 4 ...")."""
        self.slot_label.setText(text or "slot –")
        self.slot_label.setToolTip(text)

    def step_finished(self, name: str, outcome: str, detail: str) -> None:
        self._paint(name, outcome if outcome in _MARK else "failed", detail)

    def set_cycle_time(self, seconds: float) -> None:
        self.cycle_label.setText(f"cycle {seconds:.1f} s")

    def show_result(self, level: str, text: str) -> None:
        """One line under the steps: green info, orange warning, red error."""
        self.status_label.setText(text)
        self.status_label.setStyleSheet(_LEVEL_STYLE.get(level, ""))
        self.status_label.setToolTip(text)
