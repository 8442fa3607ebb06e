"""The models of the robot's motion, one module each, sharing one RK4 integrator (:mod:`.rk4`).

* :mod:`.paper` -- the paper's rigid-body model with an effective torque input, fitted per drive
  (the reproduction; stages ``fit`` -> ``simulate`` -> ``compare``);
* models fitted across the drives of one robot/surface and used to predict drives they were not
  fitted to, registered in :data:`MODELS` (name -> model object with ``fit(drives) -> params`` and
  ``simulate(params, wheels, pose0) -> path``), see :mod:`.base`.
"""
from pipeline.models.base import DriveData, FitOutcome, Model, Pose, Settings, WheelLog, drive_data  # noqa: F401
from pipeline.models.kinematic import Kinematic, Odometry
from pipeline.models.slip import Slip

#: the models fitted across drives (and plain odometry), by their name in prediction.csv
MODELS: dict[str, Model] = {m.name: m for m in (Odometry(), Kinematic(), Slip())}
