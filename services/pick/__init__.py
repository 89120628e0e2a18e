"""The pick-and-place sequence and its Qt-free parts.

* :mod:`services.pick.plan` -- geometry: second view, instance choice, grasp yaw, targets;
* :mod:`services.pick.cell_calibration` -- the calibration files a pick uses;
* :mod:`services.pick.results` -- the records a cycle produces;
* :mod:`services.pick.sequence` -- :class:`PickSequence`, the state machine (QtCore).

Importing this package imports no Qt; import :mod:`services.pick.sequence` for that.
"""
