"""The models of the robot's motion, one module each, sharing one RK4 integrator (:mod:`.rk4`).

* :mod:`.paper` -- the paper's rigid-body model with an effective torque input, fitted per drive
  (the reproduction; stages ``fit`` -> ``simulate`` -> ``compare``);
* models fitted across the drives of one robot/surface and used to predict drives they were not
  fitted to, registered in :data:`MODELS` (name -> model object with ``fit(drives) -> params`` and
  ``simulate(params, wheels, pose0) -> path``), see :mod:`.base`.

The model modules are imported on first use of :data:`MODELS` (or of a model class), not with the
package: a stage that only needs :mod:`.paper` or :mod:`.base` does not pay for scipy.optimize and
the other models' numba functions (about a second of CPU per job).
"""
from pipeline.models.base import DriveData, FitOutcome, Model, Pose, Settings, WheelLog, drive_data  # noqa: F401

#: model classes importable from the package, and the module defining each
_CLASSES = {"Kinematic": "pipeline.models.kinematic", "Odometry": "pipeline.models.kinematic",
            "Slip": "pipeline.models.slip"}


def _models() -> "dict[str, Model]":
    from pipeline.models.kinematic import Kinematic, Odometry
    from pipeline.models.slip import Slip

    return {m.name: m for m in (Odometry(), Kinematic(), Slip())}


def __getattr__(name: str):
    """``MODELS`` (the models fitted across drives, and plain odometry, by their name in
    prediction.csv) and the model classes, imported on first use (PEP 562)."""
    import importlib

    if name == "MODELS":
        value = _models()
    elif name in _CLASSES:
        value = getattr(importlib.import_module(_CLASSES[name]), name)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted([*globals(), "MODELS", *_CLASSES])
