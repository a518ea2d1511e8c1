"""Hypothesis strategies shared by the test modules (import from here, not from conftest)."""

from __future__ import annotations

import math

from hypothesis import strategies as st

import p3dof


def targets(max_heave: float = 0.07, max_angle_deg: float = 20.0) -> st.SearchStrategy[p3dof.Target]:
    """(Possibly unreachable) targets near the workspace: heave [m], roll and pitch [rad]."""
    a = math.radians(max_angle_deg)
    return st.builds(
        p3dof.Target,
        heave=st.floats(-max_heave, max_heave),
        roll=st.floats(-a, a),
        pitch=st.floats(-a, a),
    )
