"""A run: how it is assembled from a rig and URLs (:mod:`~p3dof.runtime.session`), the real-time
pipeline loop (:mod:`~p3dof.runtime.pipeline`), what it reports (:mod:`~p3dof.runtime.report`), its
scheduling (:mod:`~p3dof.runtime.realtime`), its sinks and live controls, the stepper tracking model,
the rig check done before a run.
"""
