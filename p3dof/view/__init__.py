"""The live view: a web dashboard (3-D rig, plots, status, controls) beside a running pipeline.

* :mod:`p3dof.runtime.controls` — pause, park, e-stop, live gains (what the buttons and sliders change; the
  pipeline reads them, so they live below it);
* :mod:`p3dof.view.hub` — the bridge between the control loop and the web server (a bounded queue of
  tick rows, read by the server at its own rate);
* :mod:`p3dof.view.scene3d` — the rig's URDF visuals for meshcat, posed from the motor angles;
* :mod:`p3dof.view.server` — the aiohttp server: the page, ``/api/status``, the ``/api/stream``
  WebSocket and the control endpoints (``docs/view-api.md``); :mod:`p3dof.view.policy` — who it
  answers (address, Host, Origin, token, bodies); :mod:`p3dof.view.api` — what each route answers;
  :mod:`p3dof.view.assets` — the page's files (the package's ``static/``, meshcat's viewer script);
* :mod:`p3dof.view.explorer`, :mod:`p3dof.view.explorer_pages` and :mod:`p3dof.view.jupyter` — the
  rig explorer of ``notebooks/rig_explorer.ipynb``: its model, its figures and viewer page, and the
  ipywidgets that show them (``docs/notebooks.md``).
"""

from p3dof.runtime.controls import GAIN_RANGES, Controls, Gains

__all__ = ["GAIN_RANGES", "Controls", "Gains"]
