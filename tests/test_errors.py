"""Bad input and faults (issue 8): clear messages, nothing lost, the other drives finish.

One real `snakemake` run over a raw folder holding a good drive, a good drive with wrapping tick
counters and one broken copy per data fault (tests/broken_drives.py). Every broken drive's job must
fail with a line naming the drive, the file and the problem, leave no output of the failed job, and
not stop the good drives; raw/ must be byte-for-byte unchanged. Metadata faults refuse the run up front.
"""
from __future__ import annotations

import copy
import json
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from pipeline.config import validate_drive_metadata
from pipeline.drives import discover_drives
from pipeline.errors import PipelineError
from tests.broken_drives import DATA_CASES, GOOD_CASES, build
from tests.conftest import MINIMAL_META, REPO, SNAKEMAKE, snakemake_env, tree_checksums, write_drive_folder

pytestmark = pytest.mark.slow

# Rules whose CLI module has another name.
STAGE_OF_RULE = {"commanded": "wheels"}
RULE_OUTPUTS = {"track": ["track.csv", "track_tracker.txt"], "commanded": ["commanded.csv"],
                "sync": ["sync.json"]}


@pytest.fixture(scope="module")
def faulty_run(tmp_path_factory, tiny_drive_source):
    root = tmp_path_factory.mktemp("faults")
    raw, results = root / "raw", root / "results"
    shutil.copytree(tiny_drive_source, raw / "good")
    for path in (raw / "good").rglob("*"):
        path.chmod(0o755 if path.is_dir() else 0o644)
    for case in [*DATA_CASES, *GOOD_CASES]:
        build(tiny_drive_source, raw, case)
    before = tree_checksums(raw)
    # a wheel-log fault's target is the commanded stage's own output: asking for trajectory.csv would
    # also track its video, a copy of the good drive's (the good drives track it for every stage)
    targets = [str(results / case / ("commanded.csv" if DATA_CASES[case][1] == "commanded" else "trajectory.csv"))
               for case in DATA_CASES]
    targets += [str(results / case / "slip.json") for case in ("good", *GOOD_CASES)]
    proc = subprocess.run(
        [SNAKEMAKE, "--cores", "2", "--config", f"raw_dir={raw}", f"results_dir={results}", "--", *targets],
        cwd=REPO, capture_output=True, text=True, env=snakemake_env(), timeout=1200)
    return {"raw": raw, "results": results, "proc": proc, "output": proc.stdout + proc.stderr,
            "before": before}


def test_run_fails_but_raw_is_unchanged(faulty_run):
    assert faulty_run["proc"].returncode != 0
    assert tree_checksums(faulty_run["raw"]) == faulty_run["before"]


@pytest.mark.parametrize("case", sorted(GOOD_CASES) + ["good"])
def test_good_drives_still_finish(faulty_run, case):
    slip = json.loads((faulty_run["results"] / case / "slip.json").read_text())
    assert 3.0 < slip["displacement_difference_pct"] < 10.0


@pytest.mark.parametrize("case", sorted(DATA_CASES))
def test_data_fault_message_and_no_output(faulty_run, case):
    _, rule, fault_file, words = DATA_CASES[case]
    stage = STAGE_OF_RULE.get(rule, rule)
    lines = [line for line in faulty_run["output"].splitlines()
             if line.startswith(f"slipstudy {stage} error: drive '{case}'")]
    assert lines, f"no error line for {case} from {stage}:\n{faulty_run['output'][-4000:]}"
    message = lines[0]
    assert str(faulty_run["raw"] / case / fault_file) in message, message
    assert words in message, message
    out = faulty_run["results"] / case
    for name in RULE_OUTPUTS[rule]:
        assert not (out / name).exists(), f"{name} left behind by the failed {rule} job"
    assert not (out / "trajectory.csv").exists()
    assert not [p for p in out.rglob("*") if p.name.startswith(".")], "temporary files left behind"
    assert message in (out / "logs" / f"{rule}.log").read_text()


METADATA_FAULTS = {
    # folder name -> (how to break it, words the message must contain)
    "not_yaml": (lambda f: (f / "drive.yaml").write_text("robot: leo_rover\nmarker: {frame: 0\n"),
                 "not_yaml/drive.yaml: not valid YAML at line"),
    "unknown_key": (lambda f: _meta(f, lambda m: m["marker"].update(colour="red")),
                    "unknown_key/drive.yaml: key 'marker.colour': unknown key"),
    "wrong_type": (lambda f: _meta(f, lambda m: m["marker"].update(radius_px="big")),
                   "wrong_type/drive.yaml: key 'marker.radius_px': expected number, got str 'big'"),
    "unknown_robot": (lambda f: _meta(f, lambda m: m.update(robot="curiosity")),
                      "unknown_robot/drive.yaml: key 'robot': unknown robot 'curiosity'"),
    "three_points": (lambda f: _meta(f, lambda m: m["calibration"].update(
        image_points=[[0, 0], [1, 0], [0, 1]], world_points=[[0, 0], [1, 0], [0, 1]])),
        "three_points/drive.yaml: key 'calibration.image_points': expected 2 points"),
    "two_videos": (lambda f: (f / "video.avi").write_bytes(b"x"),
                   "two_videos: expected exactly one video"),
    "no_video": (lambda f: (f / "video.mp4").unlink(), "no_video: expected exactly one video"),
    "no_log": (lambda f: (f / "wheels.csv").unlink(), "no_log: expected exactly one wheel log"),
    "bad name!": (lambda f: None, "folder name 'bad name!' is not a valid drive_id"),
}


def _meta(folder: Path, edit) -> None:
    meta = yaml.safe_load((folder / "drive.yaml").read_text())
    edit(meta)
    (folder / "drive.yaml").write_text(yaml.safe_dump(meta))


def test_metadata_faults_refuse_the_run_before_any_job(tmp_path):
    raw, results = tmp_path / "raw", tmp_path / "results"
    write_drive_folder(raw, "fine")
    for name, (breaker, _) in METADATA_FAULTS.items():
        breaker(write_drive_folder(raw, name))
    before = tree_checksums(raw)
    proc = subprocess.run([SNAKEMAKE, "--config", f"raw_dir={raw}", f"results_dir={results}"],
                          cwd=REPO, capture_output=True, text=True, env=snakemake_env(), timeout=300)
    text = proc.stdout + proc.stderr
    assert proc.returncode != 0
    for name, (_, words) in METADATA_FAULTS.items():
        assert words in text, f"{name}: {words!r} not in\n{text}"
    assert f"{len(METADATA_FAULTS)} metadata problem(s)" in text
    # the user's mistake in one message, without Snakemake's traceback around it
    assert "slipstudy error:" in text
    assert "Traceback" not in text and "WorkflowError" not in text and 'File "' not in text
    assert not results.exists(), "a job ran although the metadata was refused"
    assert tree_checksums(raw) == before


def test_fit_that_cannot_converge_is_an_error(faulty_run, tmp_path):
    """The fit CLI with an evaluation budget too small to converge: an error, not a silent result."""
    good = faulty_run["results"] / "good"
    config = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    params = {"fit": dict(config["fit"], max_nfev=1), "model": config["model"],
              "robot": dict(config["robots"]["leo_rover"], name="leo_rover")}
    out = tmp_path / "fit.json"
    proc = subprocess.run(
        [str(Path(SNAKEMAKE).parent / "python"), "-m", "pipeline.fit", "--drive", "good",
         "--params", json.dumps(params), "--trajectory", str(good / "trajectory.csv"),
         "--commanded", str(good / "commanded.csv"), "--slip-csv", str(good / "slip.csv"),
         "--out-fit", str(out)], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1
    assert "slipstudy fit error: drive 'good'" in proc.stderr
    assert "converge" in proc.stderr
    assert not out.exists()


# Fuzzing the metadata reader: any YAML document gives a list of problems, never a crash.
yaml_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=10), inner, max_size=4),
    max_leaves=12)
known_keys = st.sampled_from(["robot", "calibration", "marker", "sync", "encoder", "video", "description"])


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(known_keys | st.text(max_size=6), yaml_values, max_size=6))
def test_fuzzed_metadata_never_crashes(document):
    problems = validate_drive_metadata(document, path=Path("raw/x/drive.yaml"), drive="x",
                                       robots={"leo_rover": {}})
    assert all(p.startswith("raw/x/drive.yaml") for p in problems)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.binary(max_size=200) | st.text(max_size=200).map(str.encode))
@example(b"?")              # a null key (hypothesis found it: TypeError in the unknown-key message before)
@example(b"1: 2\nrobot: x\n")   # an int key beside a string one
def test_fuzzed_drive_yaml_bytes_give_one_clear_refusal(tmp_path, data):
    folder = tmp_path / "fz"
    shutil.rmtree(folder, ignore_errors=True)
    write_drive_folder(tmp_path, "fz")
    (folder / "drive.yaml").write_bytes(data)
    with pytest.raises(PipelineError) as err:
        discover_drives(tmp_path)
    assert "fz/drive.yaml" in str(err.value)


def test_mutated_valid_metadata_is_checked_per_key():
    meta = copy.deepcopy(MINIMAL_META)
    meta["marker"]["center_px"] = [1, 2, 3]
    problems = validate_drive_metadata(meta, path=Path("d.yaml"), drive="d")
    assert problems == ["d.yaml: key 'marker.center_px': expected at most 2 items, got 3"]
