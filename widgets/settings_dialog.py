"""The settings dialog, generated from the typed settings model (one tab a section)."""

from __future__ import annotations

from PySide6 import QtCore, QtWidgets

from services.settings import FieldInfo, Settings, SettingsError, describe, get_value, with_value

__all__ = ["SettingsDialog"]


def _tuple_text(v: tuple) -> str:
    return ", ".join(f"{x:g}" for x in v)


class SettingsDialog(QtWidgets.QDialog):
    """Edits a copy of ``settings``; :meth:`result_settings` gives the validated result.

    Each field's editor carries its unit and its description as a tooltip; a value that
    does not fit its field is reported under the tabs and keeps the dialog open.
    """

    def __init__(self, settings: Settings, *, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle("Gripsight settings")
        self._settings = settings
        self.editors: dict[str, QtWidgets.QWidget] = {}
        self._infos: dict[str, FieldInfo] = {}
        tabs = QtWidgets.QTabWidget()
        forms: dict[str, QtWidgets.QFormLayout] = {}
        for info in describe():
            if info.section not in forms:
                page = QtWidgets.QWidget()
                forms[info.section] = QtWidgets.QFormLayout(page)
                tabs.addTab(page, info.section.capitalize())
            editor = self._editor(info, get_value(settings, info.key))
            editor.setObjectName(info.key)
            editor.setToolTip(f"{info.description}" + (f" [{info.unit}]" if info.unit else ""))
            label = info.name.replace("_", " ")
            forms[info.section].addRow(label + (f" ({info.unit})" if info.unit else ""), editor)
            self.editors[info.key] = editor
            self._infos[info.key] = info
        self.error_label = QtWidgets.QLabel("")
        self.error_label.setStyleSheet("color:#ff5a50")
        self.error_label.setWordWrap(True)
        buttons = QtWidgets.QDialogButtonBox(
            QtWidgets.QDialogButtonBox.StandardButton.Ok
            | QtWidgets.QDialogButtonBox.StandardButton.Cancel
            | QtWidgets.QDialogButtonBox.StandardButton.RestoreDefaults)
        buttons.accepted.connect(self._try_accept)
        buttons.rejected.connect(self.reject)
        buttons.button(QtWidgets.QDialogButtonBox.StandardButton.RestoreDefaults).clicked.connect(
            self.restore_defaults)
        lay = QtWidgets.QVBoxLayout(self)
        lay.addWidget(tabs)
        lay.addWidget(self.error_label)
        lay.addWidget(buttons)
        self._result: Settings | None = None

    @staticmethod
    def _editor(info: FieldInfo, value) -> QtWidgets.QWidget:
        if info.choices:
            w = QtWidgets.QComboBox()
            for c in info.choices:
                w.addItem(str(c), c)
            w.setCurrentIndex(list(info.choices).index(value))
            return w
        if info.type is bool:
            w = QtWidgets.QCheckBox()
            w.setChecked(bool(value))
            return w
        if info.type is int:
            w = QtWidgets.QSpinBox()
            w.setRange(int(info.minimum if info.minimum is not None else -2**31),
                       int(info.maximum if info.maximum is not None else 2**31 - 1))
            w.setValue(int(value))
            return w
        if info.type is float:
            w = QtWidgets.QDoubleSpinBox(decimals=3)
            w.setRange(info.minimum if info.minimum is not None else -1e9,
                       info.maximum if info.maximum is not None else 1e9)
            w.setValue(float(value))
            if info.unit:
                w.setSuffix(f" {info.unit}")
            return w
        if info.type is tuple:
            return QtWidgets.QLineEdit(_tuple_text(value))
        return QtWidgets.QLineEdit(str(value))

    def _value(self, key: str):
        w, info = self.editors[key], self._infos[key]
        if isinstance(w, QtWidgets.QComboBox):
            return w.currentData()
        if isinstance(w, QtWidgets.QCheckBox):
            return w.isChecked()
        if isinstance(w, (QtWidgets.QSpinBox, QtWidgets.QDoubleSpinBox)):
            return w.value()
        text = w.text().strip()
        if info.type is tuple:
            parts = [p for p in text.replace(";", ",").split(",") if p.strip()]
            try:
                return tuple(float(p) for p in parts)
            except ValueError:
                raise SettingsError(f"{key} expects {len(info.default)} numbers separated by "
                                    f"commas, got {text!r}") from None
        return text

    def collect(self) -> Settings:
        """The settings as edited; raises :class:`SettingsError` naming the bad field."""
        s = self._settings
        for key in self.editors:
            s = with_value(s, key, self._value(key))
        return s

    @QtCore.Slot()
    def _try_accept(self) -> None:
        try:
            self._result = self.collect()
        except SettingsError as exc:
            self.error_label.setText(str(exc))
            return
        self.accept()

    @QtCore.Slot()
    def restore_defaults(self) -> None:
        d = Settings()
        for key, w in self.editors.items():
            v = get_value(d, key)
            if isinstance(w, QtWidgets.QComboBox):
                w.setCurrentIndex(w.findData(v))
            elif isinstance(w, QtWidgets.QCheckBox):
                w.setChecked(v)
            elif isinstance(w, (QtWidgets.QSpinBox, QtWidgets.QDoubleSpinBox)):
                w.setValue(v)
            else:
                w.setText(_tuple_text(v) if isinstance(v, tuple) else str(v))

    def result_settings(self) -> Settings | None:
        return self._result
