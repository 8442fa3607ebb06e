"""Script text shared by the tests that run the model kernels in a fresh process (numba's cache)."""

#: a short arc's wheel log and the slip model's start values, as a predict job has them: defines
#: ``np``, ``MODELS``, ``Pose``, ``Settings``, ``FitOutcome``, ``robot``, ``t``, ``wheels`` and ``slip``
ARC_SETUP = """
import numpy as np
from pipeline.models import MODELS, Pose, Settings
from pipeline.models.base import FitOutcome, WheelLog
robot = dict(wheel_radius_m=0.064, weight_N=61.0, wheelbase_m=0.305, track_m=0.358, body_length_m=0.414,
             body_width_m=0.438)
t = np.arange(0.0, 2.0, 0.02)
v = np.column_stack([0.1 * t, 0.3 * t, 0.1 * t, 0.3 * t])
wheels = WheelLog(t_s=t, wheel_m=np.cumsum(v, axis=0) * 0.02, speed_mps=v)
slip = FitOutcome(model="slip", ok=True, values=MODELS["slip"].start(robot))
"""
