"""Sinks for controllers people already own (the same :data:`p3dof.sinks.SINKS` registry).

* :mod:`p3dof.controllers.strings` — ``serial-string://`` and ``udp-string://``: FlyPT Mover /
  SimTools-style output strings (``<A{m1:0-1023}><B{m2:0-1023}>``, decimal or binary), for
  Thanos/motion4sim-style boards and other firmwares.
"""
