"""Unreadable stage inputs: every stage CLI fails with one line naming the drive and the file.

The valid inputs are built once per module from the session's tiny synthetic drive
(``tiny_drive_source``) by running the stages' own ``main`` in this process: wheels, sync,
trajectory, slip, fit, simulate, compare, tracker_io, validate, plots and report. The track stage is
the one exception (it is the slow one, ~13 s): its ``track.csv`` is the drive's true marker
position (``truth/marker.csv``), and its Tracker text is written from it by
``pipeline.track.to_tracker_text``.

Then, for each stage CLI, one input at a time is replaced by (a) an empty file and (b) a malformed
one (a CSV with a non-numeric row, truncated JSON, broken YAML, text where a PNG is expected), and
the stage must exit with code 1, end stderr with ``slipstudy <stage> error: drive '<id>'`` naming
the bad file, print no traceback and write no output. One input per stage is run as a real
``python -m pipeline.<stage>`` subprocess (all of them in parallel); every other input through
``pipeline.cli.run_stage`` in this process.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pandas as pd
import pytest
import yaml

from pipeline.cli import run_stage
from pipeline.config import validate_config
from tests.conftest import REPO, TINY_DRIVE

DRIVE = TINY_DRIVE

# Each stage: its arguments (name -> file in the valid results, or in the raw drive with "raw:"),
# its outputs, and the inputs to break ("<argument>" or "<argument>/<file inside that folder>").
# The first input listed is the one run as a subprocess. Argument names as in rules/*.smk.
STAGES = {
    "measured": {"params": (), "robot": False,
                 "args": {"meta": "raw:drive.yaml", "track": "track.csv"},
                 "outputs": {"out-measured": "measured.csv"},
                 "bad": ["track", "meta"]},
    "trajectory": {"params": ("trajectory",), "robot": False,
                   "args": {"measured": "measured.csv", "sync": "sync.json"},
                   "outputs": {"out-trajectory": "trajectory.csv"},
                   "bad": ["measured", "sync"]},
    "tracker_io": {"params": (), "robot": False,
                   "args": {"meta": "raw:drive.yaml", "track": "track.csv",
                            "tracker": "track_tracker.txt"},
                   "outputs": {"out-comparison": "tracker_comparison.json"},
                   "bad": ["track", "tracker", "meta"]},
    "recording": {"params": (), "robot": True,
                  "args": {"meta": "raw:drive.yaml", "video": "raw:video.mp4", "track": "track.csv",
                           "sync": "sync.json", "trajectory": "trajectory.csv",
                           "commanded": "commanded.csv", "slip-csv": "slip.csv", "fit": "fit.json",
                           "simulation": "simulation.csv"},
                  "outputs": {"out-recording": "recording.rrd"},
                  "bad": ["fit", "meta", "track", "sync", "trajectory", "commanded", "slip-csv",
                          "simulation"]},
    "plots": {"params": (), "robot": True,
              "args": {"trajectory": "trajectory.csv", "commanded": "commanded.csv",
                       "slip-csv": "slip.csv", "slip-json": "slip.json", "fit": "fit.json",
                       "simulation": "simulation.csv"},
              "outputs": {"out-dir": "plots"},
              "bad": ["simulation", "trajectory", "commanded", "slip-csv", "slip-json", "fit"]},
    "simulate": {"params": ("model",), "robot": True,
                 "args": {"fit": "fit.json", "trajectory": "trajectory.csv"},
                 "outputs": {"out-simulation": "simulation.csv"},
                 "bad": ["fit", "trajectory"]},
    "compare": {"params": (), "robot": False,
                "args": {"simulation": "simulation.csv", "trajectory": "trajectory.csv"},
                "outputs": {"out-comparison": "comparison.json"},
                "bad": ["trajectory", "simulation"]},
    # --commanded is passed by rules/model.smk but not read by the fit stage.
    "fit": {"params": ("fit", "model"), "robot": True,
            "args": {"trajectory": "trajectory.csv", "commanded": "commanded.csv",
                     "slip-csv": "slip.csv"},
            "outputs": {"out-fit": "fit.json"},
            "bad": ["slip-csv", "trajectory"]},
    "validate": {"params": (), "robot": False,
                 "args": {"meta": "raw:drive.yaml", "truth": "raw:truth", "track": "track.csv",
                          "trajectory": "trajectory.csv", "sync": "sync.json",
                          "slip-json": "slip.json"},
                 "outputs": {"out-validation": "validation.json"},
                 "bad": ["truth/marker.csv", "truth/truth.json", "track", "trajectory", "sync",
                         "slip-json"]},
    "report": {"params": (), "robot": False,
               "args": {"meta": "raw:drive.yaml", "plots-dir": "plots", "sync": "sync.json",
                        "slip-json": "slip.json", "fit": "fit.json",
                        "comparison": "comparison.json", "validation": "validation.json",
                        "tracker-comparison": "tracker_comparison.json"},
               "outputs": {"out-report": "report.html"},
               "bad": ["comparison", "meta", "sync", "slip-json", "fit", "validation",
                       "tracker-comparison", "plots-dir/fig09_trajectory.png"]},
    # study reads <results-dir>/<drive>/<file>; "results-dir" is a copy of the valid results
    "study": {"params": None, "robot": False,
              "args": {"results-dir": ".."},
              "outputs": {"out-summary": "summary.csv", "out-report": "report.html"},
              "bad": [f"results-dir/{DRIVE}/fit.json", f"results-dir/{DRIVE}/slip.json",
                      f"results-dir/{DRIVE}/comparison.json", f"results-dir/{DRIVE}/validation.json"]},
}
KINDS = ("empty", "malformed")


# ----------------------------------------------------------------------------- valid inputs

def _params_of(config: dict, sections, robot: bool) -> str:
    payload = {s: config[s] for s in sections}
    if robot:
        payload["robot"] = dict(config["robots"]["leo_rover"], name="leo_rover")
    return json.dumps(payload)


def _run_main(stage: str, argv: list[str]) -> None:
    module = __import__(f"pipeline.{stage}", fromlist=["main"])
    module.main(argv)


@pytest.fixture(scope="module")
def config() -> dict:
    return validate_config(yaml.safe_load((REPO / "config" / "config.yaml").read_text()))


@pytest.fixture(scope="module")
def valid(tmp_path_factory, tiny_drive_source, config) -> dict[str, Path]:
    """The valid results of the tiny drive: ``{"raw": drive folder, "res": its results folder}``."""
    from pipeline.track import to_tracker_text

    raw = tiny_drive_source
    res = tmp_path_factory.mktemp("stage_inputs") / "results" / DRIVE
    res.mkdir(parents=True)
    marker = pd.read_csv(raw / "truth" / "marker.csv")
    track = pd.DataFrame({"frame": marker["frame"], "t_video_s": marker["t_video_s"],
                          "u_px": marker["u_px"], "v_px": marker["v_px"], "score": 1.0,
                          "lost": False})
    track.to_csv(res / "track.csv", index=False)
    (res / "track_tracker.txt").write_text(to_tracker_text(track, width=320, height=240))
    meta, r = str(raw / "drive.yaml"), lambda n: str(res / n)

    def common(*sections, robot=False):
        return ["--drive", DRIVE, "--params", _params_of(config, sections, robot)]

    _run_main("wheels", common(robot=True) + [
        "--meta", meta, "--wheel-log", str(raw / "wheels.csv"), "--out-commanded", r("commanded.csv")])
    _run_main("measured", common() + [
        "--meta", meta, "--track", r("track.csv"), "--out-measured", r("measured.csv")])
    _run_main("sync", common("sync", "trajectory") + [
        "--meta", meta, "--measured", r("measured.csv"), "--commanded", r("commanded.csv"),
        "--out-sync", r("sync.json")])
    for stage in ("trajectory", "slip", "fit", "simulate", "compare", "tracker_io", "validate",
                  "plots", "report"):
        if stage == "slip":       # not a stage under test here
            argv = common("slip") + [
                "--trajectory", r("trajectory.csv"), "--commanded", r("commanded.csv"),
                "--out-slip-csv", r("slip.csv"), "--out-slip-json", r("slip.json")]
        else:
            argv, _ = stage_argv(stage, {"raw": raw, "res": res}, res, config)
        _run_main(stage, argv)
    for name in ("slip.json", "fit.json", "comparison.json", "validation.json", "report.html"):
        assert (res / name).is_file(), name
    return {"raw": raw, "res": res}


def stage_argv(stage: str, valid: dict[str, Path], out_dir: Path, config: dict,
               replace: dict[str, Path] | None = None) -> tuple[list[str], list[Path]]:
    """The stage's argument list on the valid inputs (some replaced), outputs under ``out_dir``."""
    spec = STAGES[stage]
    argv = ["--drive", "study" if stage == "study" else DRIVE]
    if spec["params"] is not None:
        argv += ["--params", _params_of(config, spec["params"], spec["robot"])]
    for name, source in spec["args"].items():
        path = (valid["raw"] / source[4:]) if source.startswith("raw:") else (valid["res"] / source)
        argv += [f"--{name}", str((replace or {}).get(name, path))]
    if stage == "study":
        argv += ["--drives", DRIVE]
    outputs = [out_dir / f for f in spec["outputs"].values()]
    for name, path in zip(spec["outputs"], outputs):
        argv += [f"--{name}", str(path)]
    return argv, outputs


# ----------------------------------------------------------------------------- broken inputs

def malformed(original: Path) -> bytes:
    """A broken version of a valid input, of the same kind."""
    if original.suffix == ".csv":
        header = original.read_text().splitlines()[0]
        return (header + "\n" + ",".join("oops" for _ in header.split(",")) + "\n").encode()
    if original.suffix == ".json":
        text = original.read_text()
        return text[: len(text) // 2].encode()        # truncated
    if original.suffix == ".yaml":
        return b"robot: leo_rover\ncalibration: {image_points: [[0, 0]\n"
    if original.suffix == ".png":
        return b"this is not a PNG image\n"
    return b"t\tx\ty\n0.0\tnot-a-number\t1.0\n"  # Tracker text


def broken_case(stage: str, bad: str, kind: str, valid: dict[str, Path], root: Path):
    """Copies of the inputs with ``bad`` replaced; returns (replacements, bad file, output dir)."""
    spec = STAGES[stage]
    arg, _, inner = bad.partition("/")
    source = spec["args"][arg]
    original = (valid["raw"] / source[4:]) if source.startswith("raw:") else (valid["res"] / source)
    root.mkdir(parents=True)
    if stage == "study":      # a copy of the results folder
        copy = root / "results"
        shutil.copytree(valid["res"], copy / DRIVE)
        target = copy / inner
        replace = {arg: copy}
        out_dir = copy / "study"
    elif inner:               # a folder argument: copy it, break one file inside
        copy = root / "in" / original.name
        shutil.copytree(original, copy)
        for p in copy.rglob("*"):
            p.chmod(0o755 if p.is_dir() else 0o644)
        target = copy / inner
        replace = {arg: copy}
        out_dir = root / "out"
    else:
        target = root / "in" / original.name
        target.parent.mkdir()
        replace = {arg: target}
        out_dir = root / "out"
    if stage == "study":
        reference = valid["res"].parent / inner
    else:
        reference = original / inner if inner else original
    target.write_bytes(b"" if kind == "empty" else malformed(reference))
    return replace, target, out_dir


def check_failure(stage: str, code, stderr: str, target: Path, out_dir: Path, outputs) -> None:
    assert code == 1, stderr[-2000:]
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert lines, "nothing on stderr"
    last = lines[-1]
    assert last.startswith(f"slipstudy {stage} error: drive '{DRIVE}'"), stderr[-2000:]
    assert str(target) in last, last
    assert "Traceback" not in stderr, stderr[-2000:]
    for path in outputs:
        assert not path.exists(), f"{path.name} written by the failed {stage} run"
    if out_dir.exists():
        leftovers = [p for p in out_dir.rglob("*") if p.name.startswith(".")]
        assert not leftovers, f"temporary files left behind: {leftovers}"


def test_every_stage_under_test_breaks_each_input_it_reads():
    """The table above lists each file input of each stage (but fit's unread --commanded and
    recording's video, the video stages' own domain)."""
    not_read = {"recording": {"video"}, "fit": {"commanded"}, "validate": {"meta"}}
    for stage, spec in STAGES.items():
        listed = {b.partition("/")[0] for b in spec["bad"]}
        assert listed == set(spec["args"]) - not_read.get(stage, set()), stage


# ----------------------------------------------------------------------------- the CLIs

SUBPROCESS_CASES = [(stage, spec["bad"][0], kind) for stage, spec in STAGES.items() for kind in KINDS]
IN_PROCESS_CASES = [(stage, bad, kind) for stage, spec in STAGES.items() for bad in spec["bad"][1:]
                    for kind in KINDS]


def _case_id(case) -> str:
    return "-".join(case).replace("/", "_")


@pytest.fixture(scope="module")
def subprocess_runs(valid, config, tmp_path_factory) -> dict:
    """Every subprocess case, run two at a time: case -> (returncode, stderr, target, out, outputs)."""
    root = tmp_path_factory.mktemp("stage_inputs_cli")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH")) if p))

    def run(case):
        stage, bad, kind = case
        replace, target, out_dir = broken_case(stage, bad, kind, valid, root / _case_id(case))
        argv, outputs = stage_argv(stage, valid, out_dir, config, replace)
        proc = subprocess.run([sys.executable, "-m", f"pipeline.{stage}", *argv], cwd=REPO, env=env,
                              capture_output=True, text=True, timeout=120)
        return case, (proc.returncode, proc.stderr, target, out_dir, outputs)

    with ThreadPoolExecutor(max_workers=max(2, min(4, os.cpu_count() or 2))) as pool:
        return dict(pool.map(run, SUBPROCESS_CASES))


@pytest.mark.parametrize("case", SUBPROCESS_CASES, ids=_case_id)
def test_stage_cli_subprocess_names_the_bad_file(subprocess_runs, case):
    code, stderr, target, out_dir, outputs = subprocess_runs[case]
    check_failure(case[0], code, stderr, target, out_dir, outputs)


@pytest.mark.parametrize("case", IN_PROCESS_CASES, ids=_case_id)
def test_stage_cli_in_process_names_the_bad_file(valid, config, tmp_path, capsys, case):
    stage, bad, kind = case
    replace, target, out_dir = broken_case(stage, bad, kind, valid, tmp_path / "case")
    argv, outputs = stage_argv(stage, valid, out_dir, config, replace)
    module = __import__(f"pipeline.{stage}", fromlist=["main"])
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        run_stage(module.main, argv, stage=stage)
    check_failure(stage, exit_info.value.code, capsys.readouterr().err, target, out_dir, outputs)


def test_valid_inputs_run(valid, config, tmp_path):
    """The same arguments on the untouched inputs succeed (so the failures above are the bad file's)."""
    for stage in ("simulate", "compare"):
        argv, outputs = stage_argv(stage, valid, tmp_path / stage, config)
        _run_main(stage, argv)
        assert all(p.exists() for p in outputs), stage


# ----------------------------------------------------------------------------- wrong content in JSON

@pytest.mark.parametrize("edit, key", [
    (lambda fit: fit.pop("t_start_s"), "t_start_s"),
    (lambda fit: fit.update(t_end_s="soon"), "t_end_s"),
    (lambda fit: fit.update(knots_t_s=["a", "b"]), "knots_t_s"),
    (lambda fit: fit.update(x0_m=None), "x0_m"),
    (lambda fit: fit.update(rolling_resistance="none"), "rolling_resistance"),
])
def test_simulate_names_a_missing_or_mistyped_fit_key(valid, config, tmp_path, capsys, edit, key):
    fit = json.loads((valid["res"] / "fit.json").read_text())
    edit(fit)
    target = tmp_path / "fit.json"
    target.write_text(json.dumps(fit))
    argv, outputs = stage_argv("simulate", valid, tmp_path / "out", config, {"fit": target})
    with pytest.raises(SystemExit):
        run_stage(__import__("pipeline.simulate", fromlist=["main"]).main, argv, stage="simulate")
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert str(target) in err and f"key/column '{key}'" in err, err
    assert not outputs[0].exists()


def test_plots_names_a_mistyped_fit_list(valid, config, tmp_path, capsys):
    fit = json.loads((valid["res"] / "fit.json").read_text())
    fit["torque_left_Nm"] = ["x"] * len(fit["torque_left_Nm"])
    target = tmp_path / "fit.json"
    target.write_text(json.dumps(fit))
    argv, _ = stage_argv("plots", valid, tmp_path / "out", config, {"fit": target})
    with pytest.raises(SystemExit):
        run_stage(__import__("pipeline.plots", fromlist=["main"]).main, argv, stage="plots")
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert str(target) in err and "key/column 'torque_left_Nm'" in err, err
    assert not (tmp_path / "out").exists() or not list((tmp_path / "out").glob("*.png"))


def test_a_non_numeric_column_is_named(valid, config, tmp_path, capsys):
    traj = pd.read_csv(valid["res"] / "trajectory.csv")
    traj["v_mps"] = traj["v_mps"].astype(object)
    traj.loc[3, "v_mps"] = "fast"
    target = tmp_path / "trajectory.csv"
    traj.to_csv(target, index=False)
    argv, outputs = stage_argv("compare", valid, tmp_path / "out", config, {"trajectory": target})
    with pytest.raises(SystemExit):
        run_stage(__import__("pipeline.compare", fromlist=["main"]).main, argv, stage="compare")
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert str(target) in err and "key/column 'v_mps'" in err and "'fast' in data row 4" in err, err
    assert not outputs[0].exists()
