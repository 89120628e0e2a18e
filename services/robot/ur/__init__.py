"""Universal Robots controllers (robot kind ``"ur"``): RTDE state, URScript motion and the
Dashboard server.

The codecs (:mod:`.rtde`, :mod:`.script`, :mod:`.dashboard`) are pure and Qt-free, shared
by the console's link (:mod:`.link`) and the simulated controller (``services.sim.ur``).
"""
