"""The model library panel: taught models with thumbnails; rename, delete, re-teach, and
per-model thresholds and grip force, written to the model's folder at once.

A folder that cannot be read is reported (with its file name) through :attr:`problem`
and skipped; the other models load.
"""

from __future__ import annotations

import dataclasses

from PySide6 import QtCore, QtGui, QtWidgets

from services.vision.models import Model, ModelLibrary, Thresholds, VisionInputError
from widgets.histogram_image import bgr_to_pixmap

__all__ = ["LibraryWidget"]

_THUMB_PX = 56


_METHOD_TIPS = {
    "features": "identified by features (keypoints and a homography)",
    "shape": "texture-poor: too few keypoints for features, identified by its colour "
             "region and outline shape",
}


class LibraryWidget(QtWidgets.QGroupBox):
    """Lists the models of a :class:`ModelLibrary` and edits them.

    Parameters
    ----------
    library : ModelLibrary
    parent : QWidget, optional
    """

    models_changed = QtCore.Signal(object)   # tuple[Model, ...], after every (re)load
    selection_changed = QtCore.Signal(str)   # model name, "" for none
    teach_requested = QtCore.Signal()        # "Teach new": the pane should go to teach mode
    reteach_requested = QtCore.Signal(str)   # the next box replaces this model's crop
    problem = QtCore.Signal(str, str)        # level, message (for the log)

    def __init__(self, library: ModelLibrary, *, parent: QtWidgets.QWidget | None = None):
        super().__init__("Object models", parent)
        self.library = library
        self.models: tuple[Model, ...] = ()
        self._reported: set[str] = set()
        self._status: dict[str, str] = {}

        self.list = QtWidgets.QListWidget()
        self.list.setObjectName("model_list")
        self.list.setIconSize(QtCore.QSize(_THUMB_PX, _THUMB_PX))
        self.list.setMinimumHeight(3 * (_THUMB_PX + 6))
        self.list.currentItemChanged.connect(self._on_current)
        self.empty_hint = QtWidgets.QLabel("No models yet: press “Teach new…”, then drag a box "
                                           "around an object on the camera image.")
        self.empty_hint.setWordWrap(True)
        self.empty_hint.setStyleSheet("color:#888;")

        self.teach_button = QtWidgets.QPushButton("Teach new…")
        self.teach_button.setToolTip("Drag a box around an object on the camera image")
        self.teach_button.clicked.connect(self.teach_requested)
        self.reteach_button = QtWidgets.QPushButton("Re-teach")
        self.reteach_button.setToolTip("The next box dragged on the image replaces this "
                                       "model's crop (name, thresholds and grip force stay)")
        self.reteach_button.clicked.connect(self._on_reteach)
        self.delete_button = QtWidgets.QPushButton("Delete")
        self.delete_button.clicked.connect(self.ask_delete)
        buttons = QtWidgets.QHBoxLayout()
        for b in (self.teach_button, self.reteach_button, self.delete_button):
            buttons.addWidget(b)

        self.name_edit = QtWidgets.QLineEdit()
        self.name_edit.setObjectName("model_name")
        self.min_inliers = QtWidgets.QSpinBox(minimum=4, maximum=1000)
        self.min_inliers.setToolTip("Fewest RANSAC inliers of the homography to accept")
        self.min_colour = QtWidgets.QDoubleSpinBox(minimum=0.0, maximum=255.0, decimals=0,
                                                   singleStep=5.0)
        self.min_colour.setToolTip("Smallest colour score (0–255) inside the outline to "
                                   "accept the colour; the model's own teaching box "
                                   "scores 200")
        self.ratio = QtWidgets.QDoubleSpinBox(minimum=0.30, maximum=0.99, decimals=2,
                                              singleStep=0.05)
        self.ratio.setToolTip("Lowe's ratio test for the k-NN (k = 2) matches")
        self.grip_force = QtWidgets.QDoubleSpinBox(minimum=0.5, maximum=40.0, decimals=1,
                                                   singleStep=0.5, suffix=" N")
        self.grip_force.setToolTip("Grip force the pick sequence uses for this object")
        self.apply_button = QtWidgets.QPushButton("Apply")
        self.apply_button.setObjectName("model_apply")
        self.apply_button.clicked.connect(self.apply_edits)
        self.message = QtWidgets.QLabel()
        self.message.setWordWrap(True)
        self.message.setObjectName("library_message")
        form = QtWidgets.QFormLayout()
        form.addRow("Name", self.name_edit)
        form.addRow("Min inliers", self.min_inliers)
        form.addRow("Min colour score", self.min_colour)
        form.addRow("Ratio", self.ratio)
        form.addRow("Grip force", self.grip_force)
        form.addRow("", self.apply_button)
        self.editor = QtWidgets.QWidget()
        self.editor.setLayout(form)

        lay = QtWidgets.QVBoxLayout(self)
        lay.addWidget(self.list, 1)
        lay.addWidget(self.empty_hint)
        lay.addLayout(buttons)
        lay.addWidget(self.editor)
        lay.addWidget(self.message)
        self._confirm: QtWidgets.QMessageBox | None = None
        self._set_editor(None)

    # --- loading ------------------------------------------------------------------------
    def reload(self, *, select: str | None = None) -> tuple[Model, ...]:
        """Read the library again; report unreadable folders; keep or set the selection."""
        keep = select if select is not None else self.selected_name()
        models, problems = self.library.load()
        for msg in problems:
            if msg not in self._reported:
                self._reported.add(msg)
                self.problem.emit("warning", f"model library: skipped {msg}")
        self.models = tuple(models)
        self.list.blockSignals(True)
        self.list.clear()
        for m in self.models:
            item = QtWidgets.QListWidgetItem(QtGui.QIcon(bgr_to_pixmap(m.crop, max_side=_THUMB_PX)),
                                             self._item_text(m))
            item.setData(QtCore.Qt.ItemDataRole.UserRole, m.name)
            item.setToolTip(f"{m.name}: taught {m.created}, {m.n_keypoints} keypoints "
                            f"({m.detector.name}), box {m.roi[2]}×{m.roi[3]} px; "
                            + _METHOD_TIPS[m.method]
                            + ("" if m.light_histogram is not None else
                               "; colour checked the paper's way (taught before the "
                               "light-stable check: re-teach it to have that)"))
            self.list.addItem(item)
        self.list.blockSignals(False)
        row = next((i for i, m in enumerate(self.models) if m.name == keep), 0 if models else -1)
        self.list.setCurrentRow(row)
        self.empty_hint.setVisible(not self.models)
        self._on_current(self.list.currentItem(), None)
        self.models_changed.emit(self.models)
        return self.models

    def _item_text(self, m: Model) -> str:
        t = m.thresholds
        status = self._status.get(m.name, "")
        how = f"{m.n_keypoints} kp · ≥{t.min_inliers} inliers" if m.method == "features" \
            else f"shape ({m.n_keypoints} kp)"
        return (f"{m.name}\n{how} · colour "
                f"≥{t.min_colour_score:.0f} · {m.grip_force_n:.1f} N"
                + (f"\n{status}" if status else ""))

    def set_status(self, name: str, text: str) -> None:
        """A short line under a model (e.g. its latest identification)."""
        if self._status.get(name) == text:
            return
        self._status[name] = text
        for i, m in enumerate(self.models):
            if m.name == name:
                self.list.item(i).setText(self._item_text(m))

    # --- selection and editing ----------------------------------------------------------
    def selected_name(self) -> str:
        item = self.list.currentItem()
        return "" if item is None else str(item.data(QtCore.Qt.ItemDataRole.UserRole))

    def selected_model(self) -> Model | None:
        name = self.selected_name()
        return next((m for m in self.models if m.name == name), None)

    def select(self, name: str) -> None:
        for i, m in enumerate(self.models):
            if m.name == name:
                self.list.setCurrentRow(i)

    def _on_current(self, item, _previous) -> None:
        self._set_editor(self.selected_model() if item is not None else None)
        self.selection_changed.emit(self.selected_name())

    def _set_editor(self, m: Model | None) -> None:
        on = m is not None
        for w in (self.editor, self.reteach_button, self.delete_button):
            w.setEnabled(on)
        spins = (self.min_inliers, self.min_colour, self.ratio, self.grip_force)
        for spin in spins:  # nothing selected: dashes, not a made-up value
            spin.setSpecialValueText("–" if m is None else "")
        if m is None:
            self.name_edit.clear()
            for spin in spins:
                spin.setValue(spin.minimum())
            return
        self.name_edit.setText(m.name)
        self.min_inliers.setValue(m.thresholds.min_inliers)
        self.min_colour.setValue(m.thresholds.min_colour_score)
        self.ratio.setValue(m.thresholds.ratio)
        self.grip_force.setValue(m.grip_force_n)

    def _fail(self, what: str, exc: Exception) -> None:
        text = f"{what}: {exc}"
        self.message.setText(text)
        self.message.setStyleSheet("color:#ff5a50;")
        self.problem.emit("error", f"model library: {text}")

    @QtCore.Slot()
    def apply_edits(self) -> None:
        """Write the editor's name, thresholds and grip force to the selected model."""
        m = self.selected_model()
        if m is None:
            return
        name = m.name
        try:
            new_name = self.name_edit.text().strip()
            if new_name != m.name:
                m = self.library.rename(m.name, new_name)
                name = m.name
            thr = Thresholds(self.min_inliers.value(), self.min_colour.value(),
                             round(self.ratio.value(), 2))
            if thr != m.thresholds or self.grip_force.value() != m.grip_force_n:
                self.library.save(dataclasses.replace(m, thresholds=thr,
                                                      grip_force_n=self.grip_force.value()))
        except (VisionInputError, OSError) as exc:
            self._fail(f"could not change “{m.name}”", exc)
            self.reload(select=name)
            return
        self.message.setText(f"saved “{name}”")
        self.message.setStyleSheet("")
        self.reload(select=name)

    def _on_reteach(self) -> None:
        name = self.selected_name()
        if name:
            self.message.setText(f"Drag a box on the image to re-teach “{name}”.")
            self.message.setStyleSheet("")
            self.reteach_requested.emit(name)

    @QtCore.Slot()
    def ask_delete(self) -> None:
        """Ask before deleting the selected model (the box is non-blocking)."""
        name = self.selected_name()
        if not name:
            return
        box = QtWidgets.QMessageBox(
            QtWidgets.QMessageBox.Icon.Question, "Delete model",
            f"Delete the model “{name}” and its files?",
            QtWidgets.QMessageBox.StandardButton.Yes | QtWidgets.QMessageBox.StandardButton.No,
            self)
        box.setObjectName("confirm_delete")
        yes = box.button(QtWidgets.QMessageBox.StandardButton.Yes)
        box.finished.connect(lambda _r, n=name: self.delete(n)
                             if box.clickedButton() is yes else None)
        self._confirm = box
        box.open()

    def delete(self, name: str) -> None:
        """Delete a model now."""
        try:
            self.library.delete(name)
        except (VisionInputError, OSError) as exc:
            self._fail(f"could not delete “{name}”", exc)
        else:
            self.message.setText(f"deleted “{name}”")
            self.message.setStyleSheet("")
            self._status.pop(name, None)
        self.reload()
