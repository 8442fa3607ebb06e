"""Prediction folds: leave one out up to prediction.max_folds drives, k-fold beyond; no leak."""
from __future__ import annotations

import subprocess

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from pipeline.errors import PipelineError
from pipeline.models import FitOutcome
from pipeline.predict import predict_from_fits
from pipeline.surfaces import fold_training, prediction_folds, study_files
from tests.conftest import MINIMAL_META, REPO, SNAKEMAKE, snakemake_env, write_drive_folder

IDS = st.lists(st.text("abcdefgh_", min_size=1, max_size=6), min_size=1, max_size=40, unique=True)


@settings(max_examples=200, deadline=None)
@given(ids=IDS, k=st.integers(2, 12))
def test_every_drive_in_one_fold_and_never_fitted_on_itself(ids, k):
    folds = prediction_folds(ids, k)
    assert sorted(d for f in folds for d in f) == sorted(ids)
    assert len(folds) == min(len(ids), k)
    if len(ids) <= k:                                   # leave one out
        assert all(len(f) == 1 for f in folds)
    sizes = [len(f) for f in folds]
    assert max(sizes) - min(sizes) <= 1                 # balanced folds
    for i, f in enumerate(folds):
        held, train = fold_training(ids, i, k)
        assert held == f
        if len(ids) == 1:
            assert train == held                        # a lone drive: in sample
        else:
            assert not set(train) & set(held) and sorted(train + held) == sorted(ids)


def test_folds_do_not_depend_on_the_order_given():
    ids = [f"d{i:02d}" for i in range(11)]
    assert prediction_folds(ids, 4) == prediction_folds(list(reversed(ids)), 4)
    assert prediction_folds(ids, 4)[0] == ["d00", "d04", "d08"]


def test_fit_outcome_round_trips_through_json():
    out = FitOutcome(model="slip", ok=True, values={"mu": 0.4, "r": 0.061}, stderr={"mu": 0.01, "r": float("nan")},
                     units={"mu": "", "r": "m"}, drives=["a", "b"], n_samples=12, residual_rms_m=0.002,
                     message="done", extra={"nfev": 5})
    back = FitOutcome.from_json(out.to_json())
    assert back.values == out.values and back.drives == out.drives and back.extra == {"nfev": 5}
    assert back.stderr["mu"] == 0.01 and np.isnan(back.stderr["r"]) and back.residual_rms_m == 0.002


def test_a_fit_containing_the_predicted_drive_is_refused():
    target = type("D", (), {"drive_id": "a"})()
    with pytest.raises(PipelineError, match="contains the predicted drive"):
        predict_from_fits(target, {}, ["a", "b"], False, {}, None)


def test_the_fold_records_every_model_and_the_prediction_reads_only_the_fold():
    """A fold's fit holds every model's outcome, plain odometry's nominal parameters included; the
    prediction takes them from the fold alone (a model missing from the fold is not fitted then)."""
    from pipeline.fold_fit import fit_fold
    from pipeline.models import MODELS, Settings
    from pipeline.predict import predict_fold
    from test_models_kinematic import ROBOT, synthetic_drive

    target = synthetic_drive("a", [0, 0.3, 0.3, 0], [0, 0.4, 0.4, 0])
    other = synthetic_drive("b", [0, 0.3, 0.3, 0.3, 0], [0, 0.4, 0.4, 0.4, 0])
    fold = fit_fold([other], ["a"], dict(ROBOT, kinematics="mecanum"), Settings(max_nfev=20))
    assert set(fold["models"]) == set(MODELS) and fold["fitted_on"] == ["b"] and not fold["in_sample"]
    odo = fold["models"]["odometry"]
    assert odo["ok"] and {p["name"]: p["value"] for p in odo["parameters"]}["effective_radius_m"] \
        == ROBOT["wheel_radius_m"]
    _, summary = predict_fold(target, fold, ROBOT, Settings())
    assert summary["odometry"]["ok"], summary["odometry"]
    assert summary["odometry"]["parameters"]["effective_radius_m"] == ROBOT["wheel_radius_m"]
    del fold["models"]["odometry"]
    _, summary = predict_fold(target, fold, ROBOT, Settings())
    assert not summary["odometry"]["ok"] and "no fit of this model in the fold" in summary["odometry"]["message"]


def test_an_in_sample_fold_takes_the_surfaces_fit_instead_of_fitting_again():
    """A lone drive's fold is fitted on the surface's drives with the surface's robot and
    settings: with ``surface_fit`` (study/surfaces/<robot>/<surface>.json) the fold holds the same
    models as a fold fitted anew, taken from the entry (a marked entry shows through), and only
    an in-sample fold on the same drives takes it."""
    from pipeline.fold_fit import fit_fold
    from pipeline.models import MODELS, Settings
    from pipeline.surfaces import fit_models
    from test_models_kinematic import ROBOT, synthetic_drive

    settings = Settings(max_nfev=20)
    lone = synthetic_drive("a", [0, 0.3, 0.3, 0], [0, 0.4, 0.4, 0])
    entry = {"drives": ["a"], "models": {n: f.to_json() for n, f in fit_models([lone], ROBOT, settings).items()}}
    fresh = fit_fold([lone], ["a"], ROBOT, settings)
    assert fresh["in_sample"] and fit_fold([lone], ["a"], ROBOT, settings, surface_fit=entry) == fresh
    assert list(fresh["models"]) == list(MODELS) and entry["models"]["kinematic"]["ok"]
    marked = {"drives": ["a"], "models": {n: dict(m, message="from the surface") for n, m in entry["models"].items()}}
    taken = fit_fold([lone], ["a"], ROBOT, settings, surface_fit=marked)["models"]
    assert {n for n, m in taken.items() if m["message"] == "from the surface"} == set(entry["models"])
    assert taken["odometry"] == fresh["models"]["odometry"]            # nominal: computed here
    other = synthetic_drive("b", [0, 0.3, 0.3, 0.3, 0], [0, 0.4, 0.4, 0.4, 0])
    held_out = fit_fold([other], ["a"], ROBOT, settings, surface_fit=marked)  # not in sample: fitted
    assert all(m["message"] != "from the surface" for m in held_out["models"].values())
    with pytest.raises(PipelineError, match=r"surface's fit is of drives \['b'\].*rerun its surface_fit job"):
        fit_fold([lone], ["a"], ROBOT, settings, surface_fit=dict(marked, drives=["b"]))


def _surface_fit(robot, surface, drives, mark):
    """A robot/surface's fit as pipeline.surface_fit writes it (``mark``: one parameter's value)."""
    models = {"kinematic": {"model": "kinematic", "ok": True, "parameters": [{"name": "r", "value": mark}]}}
    return {"robot": robot, "surface": surface, "drives": drives, "models": models,
            "odometry": {"robot": robot, "surface": surface, "ok": True, "effective_radius_m": mark}}


def test_the_study_files_join_the_surfaces_fits_in_the_order_of_their_first_drive():
    """study/surfaces.json and study/odometry.json list the robot/surfaces in the order the fit of
    them all in one job gave them (pipeline.surfaces.groups_of: by their first drive id), whatever
    the order of the files; a robot/surface without a kinematic fit has no odometry entry."""
    z = _surface_fit("leo", "zinc", ["a", "c"], 1.0)
    m = _surface_fit("leo", "mud", ["b"], 2.0)
    m["odometry"] = None
    k = _surface_fit("arm", "kelp", ["d"], 3.0)
    odometry, surfaces = study_files([k, m, z])
    assert list(surfaces) == ["leo/zinc", "leo/mud", "arm/kelp"] and list(odometry) == ["leo/zinc", "arm/kelp"]
    assert (odometry, surfaces) == study_files([z, m, k])
    assert surfaces["leo/zinc"] == {key: z[key] for key in ("robot", "surface", "drives", "models")}
    assert list(surfaces["leo/zinc"]) == ["robot", "surface", "drives", "models"]
    assert odometry["leo/zinc"] is z["odometry"]
    with pytest.raises(PipelineError, match="leo/zinc is fitted twice") as err:
        study_files([z, dict(z, drives=["e"])], ["one.json", "two.json"])
    assert err.value.file == "two.json"
    broken = {k: v for k, v in z.items() if k != "models"}
    with pytest.raises(PipelineError, match="key missing.*surface_fit") as err:
        study_files([k, broken], ["k.json", "z.json"])
    assert (err.value.file, err.value.key) == ("z.json", "models")


def test_a_surfaces_folds_wait_for_its_own_fit_only(tmp_path):
    """One surface_fit job per robot/surface; the in-sample fold of a lone drive needs its own
    surface's fit, not the others' nor study/surfaces.json (planned, not run: placeholder drives)."""
    raw = tmp_path / "raw"
    for name, surface in (("a1", "asphalt"), ("a2", "asphalt"), ("b1", "basalt")):
        write_drive_folder(raw, name, dict(MINIMAL_META, surface=surface))
    results = tmp_path / "results"

    def planned(*targets):
        proc = subprocess.run([SNAKEMAKE, "-n", "-p", "--cores", "1", *targets, "--config", f"raw_dir={raw}",
                               f"results_dir={results}"],
                              cwd=REPO, capture_output=True, text=True, env=snakemake_env(), timeout=300)
        assert proc.returncode == 0, proc.stderr[-2000:]
        text = proc.stdout + proc.stderr
        jobs = {}
        for line in text[text.index("Job stats:"):].splitlines()[3:]:
            parts = line.split()
            if len(parts) == 2 and parts[1].isdigit() and parts[0] != "total":
                jobs[parts[0]] = int(parts[1])
        return jobs, text

    jobs, text = planned(str(results / "study" / "folds" / "leo_rover" / "basalt" / "fold0.json"))
    assert jobs.get("surface_fit") == 1 and "surfaces" not in jobs, jobs
    assert "study/surfaces/leo_rover/basalt.json" in text and "asphalt.json" not in text
    assert "--surface-fit" in text
    jobs, text = planned(str(results / "study" / "surfaces.json"))
    assert jobs.get("surface_fit") == 2 and jobs.get("surfaces") == 1 and "fold_fit" not in jobs, jobs


def test_a_prediction_reads_its_training_drives_wheel_logs(tmp_path):
    """The prediction of a drive gets the commanded.csv of the drives its fold is fitted on (their
    envelope: check prediction_outside_training), and an in-sample one none (planned, not run)."""
    raw = tmp_path / "raw"
    for name, surface in (("a1", "asphalt"), ("a2", "asphalt"), ("b1", "basalt")):
        write_drive_folder(raw, name, dict(MINIMAL_META, surface=surface))
    results = tmp_path / "results"
    proc = subprocess.run([SNAKEMAKE, "-n", "-p", "--cores", "1", str(results / "a1" / "prediction.json"),
                           str(results / "b1" / "prediction.json"), "--config", f"raw_dir={raw}",
                           f"results_dir={results}"],
                          cwd=REPO, capture_output=True, text=True, env=snakemake_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    commands = [line for line in (proc.stdout + proc.stderr).splitlines() if "pipeline.predict" in line]
    by_drive = {d: next(c for c in commands if f"--drive {d} " in c) for d in ("a1", "b1")}
    assert f'"a2": "{results}/a2/commanded.csv"' in by_drive["a1"], by_drive["a1"]
    assert "a1/commanded.csv" not in by_drive["a1"].split("--training-commanded-json")[1].split("--out")[0]
    assert "--training-commanded-json '{}'" in by_drive["b1"], by_drive["b1"]


@settings(max_examples=300, deadline=None)
@given(ids=IDS, k=st.integers(2, 12), cap=st.sampled_from([0, 1, 2, 3, 5, 8, 16]))
def test_a_capped_fold_fits_on_that_many_of_its_training_drives_and_never_a_held_out_one(ids, k, cap):
    """prediction.max_training_drives: a fold is fitted on at most that many of its training drives,
    all from the other folds, none twice; 0 (no cap) or a training set within it: all of them."""
    folds = prediction_folds(ids, k)
    for i in range(len(folds)):
        held, train = fold_training(ids, i, k, cap)
        _, whole = fold_training(ids, i, k)
        assert held == folds[i]
        if len(folds) == 1:
            assert train == held                        # a lone drive: in sample, whatever the cap
            continue
        assert set(train) <= set(whole) and not set(train) & set(held) and len(set(train)) == len(train)
        assert len(train) == (min(len(whole), cap) if cap else len(whole))
        if not cap or len(whole) <= cap:
            assert train == whole                       # the order of the folds, as without a cap


def test_the_drives_a_capped_fold_fits_on_are_spread_over_its_training_drives():
    from pipeline.surfaces import spread

    ids = [f"d{i:02d}" for i in range(20)]
    assert spread(ids, 4) == ["d02", "d07", "d12", "d17"] and spread(ids, 30) == ids and spread(ids, 1) == ["d10"]
    # fold 0 of 4 holds d00, d04, ..., d16: 6 of the other 15, the middle one of each run of 2-3
    held, train = fold_training(ids, 0, 4, 6)
    assert held == ["d00", "d04", "d08", "d12", "d16"]
    assert train == ["d02", "d05", "d09", "d11", "d15", "d18"]


def test_the_workflow_fits_a_fold_on_at_most_max_training_drives(tmp_path):
    """The cap reaches the fold's job and its prediction's envelope (planned, not run)."""
    raw = tmp_path / "raw"
    for name in ("a1", "a2", "a3"):
        write_drive_folder(raw, name, dict(MINIMAL_META, surface="asphalt"))
    results = tmp_path / "results"
    cap = tmp_path / "cap.yaml"
    cap.write_text("prediction:\n  max_training_drives: 1\n")
    proc = subprocess.run([SNAKEMAKE, "-n", "-p", "--cores", "1", str(results / "a1" / "prediction.json"),
                           "--configfile", str(cap), "--config", f"raw_dir={raw}", f"results_dir={results}"],
                          cwd=REPO, capture_output=True, text=True, env=snakemake_env(), timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = (proc.stdout + proc.stderr).splitlines()
    fold = next(c for c in lines if "pipeline.fold_fit" in c and "--fold 0 " in c)
    spec = fold.split("--drives-json ")[1].split(" --held-out")[0]
    # fold 0 holds a1; of a2 and a3 the cap keeps one (the middle of the 2 sorted: a3)
    assert '"a3"' in spec and '"a2"' not in spec and '"a1"' not in spec, spec
    predict = next(c for c in lines if "pipeline.predict" in c and "--drive a1 " in c)
    assert "a3/commanded.csv" in predict and "a2/commanded.csv" not in predict, predict
