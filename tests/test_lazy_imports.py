"""Start-up cost of the stage processes: a stage imports only the heavy libraries it uses.

Every job of the workflow is a new ``python -m pipeline.<stage>`` process, so an import at module level
is paid once per job (scipy.optimize about 0.9 s of CPU, numba 0.4 s, matplotlib.pyplot 0.8 s on the
project's machine). Each case imports the stage module in a fresh interpreter and lists the heavy
modules that ended up in ``sys.modules``.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
HEAVY = ("numba", "scipy.optimize", "scipy.signal", "scipy.interpolate", "matplotlib", "cv2", "rerun",
         "pandas")


def loaded_after(statement: str) -> set[str]:
    """The modules of :data:`HEAVY` loaded by ``statement`` in a fresh interpreter."""
    code = (f"import sys, json\n{statement}\n"
            f"print(json.dumps([m for m in {list(HEAVY)!r} if m in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                         check=True)
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


# stage module -> heavy modules it must not import when imported (it does not use them)
NOT_LOADED = {
    # the paper's model alone: numba yes, but not the models fitted across drives (scipy.optimize)
    "pipeline.simulate": {"scipy.optimize", "scipy.signal", "matplotlib", "cv2", "rerun"},
    "pipeline.models": {"numba", "scipy.optimize", "matplotlib"},
    "pipeline.fold_fit": {"numba", "scipy.optimize", "pandas"},
    "pipeline.surface_fit": {"numba", "scipy.optimize", "pandas"},
    "pipeline.surfaces": {"numba", "scipy.optimize", "pandas"},
    "pipeline.report": {"numba", "pandas", "matplotlib"},
    "pipeline.trajectory": {"numba", "scipy.optimize", "scipy.signal", "matplotlib"},
    "pipeline.plots": {"numba", "scipy.optimize", "cv2", "rerun"},
    "pipeline.recording": {"numba", "scipy.optimize", "matplotlib"},
}


@pytest.mark.parametrize("module", sorted(NOT_LOADED))
def test_stage_import_leaves_heavy_modules_out(module):
    loaded = loaded_after(f"import {module}")
    assert not loaded & NOT_LOADED[module], f"importing {module} loaded {sorted(loaded & NOT_LOADED[module])}"


def test_models_registry_loads_on_first_use():
    """``MODELS`` and the model classes still come from the package, loaded when first asked for."""
    code = ("import sys\nimport pipeline.models as m\nassert 'pipeline.models.slip' not in sys.modules\n"
            "from pipeline.models import MODELS, Slip, Kinematic, Odometry\n"
            "assert m.MODELS is MODELS and sorted(MODELS) == ['kinematic', 'odometry', 'slip']\n"
            "assert isinstance(MODELS['slip'], Slip) and isinstance(MODELS['kinematic'], Kinematic)\n"
            "assert isinstance(MODELS['odometry'], Odometry)\n"
            "assert 'MODELS' in dir(m)\n"
            "try:\n    m.NoSuchModel\nexcept AttributeError as e:\n    print('ok', e)\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("ok") and "NoSuchModel" in out.stdout


def test_a_stage_process_runs_one_blas_thread_unless_told_otherwise():
    """pipeline/__init__.py sets OPENBLAS_NUM_THREADS before numpy loads (a spin-waiting BLAS thread
    per core made the slip fit's SVDs 100x slower on the busy 2-core machine); a user's own value
    stands."""
    import os

    code = "import pipeline, numpy, os; print(os.environ['OPENBLAS_NUM_THREADS'])"
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    for given, expected in ((None, "1"), ("2", "2")):
        run_env = env if given is None else dict(env, OPENBLAS_NUM_THREADS=given)
        out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True,
                             env=run_env)
        assert out.stdout.strip() == expected
