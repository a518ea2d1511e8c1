"""Will the rig carry its load: closed-loop inverse dynamics, missed-step prediction (torque against
the motor's curve) and the design sweep.
"""
