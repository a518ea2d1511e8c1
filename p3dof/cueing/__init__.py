"""Motion cueing: game telemetry (vehicle accelerations and rates) to platform targets. Filter
primitives and settings, the classical washout, model-predictive cueing, effects, and the perception
model that scores them.
"""
