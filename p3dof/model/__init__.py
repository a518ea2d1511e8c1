"""The platform itself, with no solver, engine or I/O: Table I geometry, poses and targets, the closed-
form kinematics and the paper's literal transforms, motor limits and mountings, the motor library,
the generated URDF, the workspace, the rig file.
"""
