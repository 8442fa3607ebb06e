"""The compiled model kernels load from numba's on-disk cache in a new process (no compile per job)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from kernel_scripts import ARC_SETUP

ROOT = Path(__file__).resolve().parent.parent

# a kinematic and a slip simulation of a short arc, as a predict job runs them
SCRIPT = ARC_SETUP + """
kin = FitOutcome(model="kinematic", ok=True, values=dict(effective_radius_m=0.063, icr_expansion=1.5,
                                                         point_x_m=0.0, point_y_m=0.0))
for name, out in (("slip", slip), ("kinematic", kin)):
    p = MODELS[name].simulate(out, wheels, Pose(0.0, 0.0, 0.0), t[5:], robot, Settings())
    assert np.all(np.isfinite(p[["x_m", "y_m"]].to_numpy()))
# the slip fit's Jacobian: the tangent-linear run
from pipeline.models.slip import Geometry, pack, simulate_tangent
geom = Geometry(robot)
_, dpath = simulate_tangent(pack(slip.values, geom, Settings()), (0.0, 0.0), wheels, t[5:], (0.0, 0.0), 0.0, 0.0,
                            0.005, geom)
assert np.all(np.isfinite(dpath))
"""


@pytest.mark.slow
def test_second_process_loads_the_kernels_from_the_cache(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))

    def run():
        subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, env=env, check=True)
        return sorted(p.name for p in tmp_path.rglob("*.nb*"))

    first = run()            # cold: compiles and writes the cache
    for kernel in ("slip_kernel._integrate_batch", "slip_kernel._integrate_tangent", "kinematic._integrate_pose"):
        assert any(kernel in f for f in first), kernel
    # warm: every kernel found in the cache, nothing compiled or written again (a kernel taking the
    # rhs as an argument missed the cache and added an entry every process)
    assert run() == first
