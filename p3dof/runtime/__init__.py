"""A run: the real-time pipeline loop, its sinks and live controls, the stepper tracking model, the rig
check done before a run.
"""
