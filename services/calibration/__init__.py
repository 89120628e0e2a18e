"""Calibration on the robot and on the simulated cell (the algorithms are in
:mod:`services.vision.calibration`).

* :mod:`services.calibration.plan` -- view plans: where to pose the camera over the board;
* :mod:`services.calibration.run` -- :class:`ViewPlanRun`, a plan run through the robot
  link, and the job threads that compute for it (QtCore);
* :mod:`services.calibration.coverage` -- how well the captured views cover the image;
* :mod:`services.calibration.sim` -- the headless calibration on the simulated cell.

Importing this package imports no Qt; import :mod:`services.calibration.run` for that.
"""
