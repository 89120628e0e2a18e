"""Robotiq 2F-85 / 2F-140 adaptive grippers over Modbus RTU (gripper kind ``"robotiq-2f"``).

* :mod:`.registers` — the register map, its fields and the units of each model (Qt-free);
* :mod:`.rtu` — Modbus RTU framing and CRC from pymodbus, fed byte chunks (Qt-free);
* :mod:`.link` — :class:`~services.gripper.robotiq.link.RobotiqGripperLink`, the
  console's link (QSerialPort), with the commands and signals of every gripper link.
"""
