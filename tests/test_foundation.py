"""Foundation: config and drive.yaml schemas, drive discovery, metadata refused before any job."""
from __future__ import annotations

import copy
import subprocess

import pytest
import yaml

from pipeline.config import load_drive_metadata, read_yaml, validate_config
from pipeline.drives import discover_drives
from pipeline.errors import PipelineError
from tests.conftest import MINIMAL_META, REPO, SNAKEMAKE, snakemake_env, tree_checksums, write_drive_folder


def repo_config() -> dict:
    return yaml.safe_load((REPO / "config" / "config.yaml").read_text())


def test_repo_config_is_valid_and_holds_table_1():
    config = validate_config(repo_config())
    leo = config["robots"]["leo_rover"]
    assert leo["wheel_radius_m"] == 0.064
    assert leo["weight_N"] == 61
    assert leo["effective_torque_Nm"] == 0.133
    assert leo["mu_longitudinal"] == leo["mu_transverse"] == 0.7
    assert (leo["wheelbase_m"], leo["track_m"]) == (0.305, 0.358)


def test_config_errors_name_the_key():
    bad = repo_config()
    bad["model"]["rk4_step_s"] = "small"
    del bad["robots"]["leo_rover"]["weight_N"]
    with pytest.raises(PipelineError) as err:
        validate_config(bad)
    text = str(err.value)
    assert "model.rk4_step_s" in text and "expected number" in text
    assert "robots.leo_rover.weight_N" in text and "missing required key" in text


def test_a_lower_case_boolean_from_the_command_line_is_refused_with_the_spelling_that_works():
    """snakemake --config fork_server=true gives the string 'true' (True gives a boolean)."""
    bad = repo_config()
    bad["fork_server"] = "true"
    with pytest.raises(PipelineError, match=r"fork_server.*expected boolean.*--config fork_server=True"):
        validate_config(bad)
    bad["fork_server"] = "maybe"
    with pytest.raises(PipelineError) as err:
        validate_config(bad)
    assert "--config" not in str(err.value)


def meta_with(path_value: tuple[str, ...], value) -> dict:
    meta = copy.deepcopy(MINIMAL_META)
    node = meta
    for key in path_value[:-1]:
        node = node.setdefault(key, {})
    if value is KeyError:
        del node[path_value[-1]]
    else:
        node[path_value[-1]] = value
    return meta


@pytest.mark.parametrize(
    "key_path, value, expected",
    [
        (("marker", "colour"), "red", "key 'marker.colour': unknown key"),
        (("robot",), KeyError, "key 'robot': missing required key"),
        (("marker", "radius_px"), KeyError, "key 'marker.radius_px': missing required key"),
        (("marker", "frame"), "zero", "key 'marker.frame': expected integer, got str 'zero'"),
        (("marker", "radius_px"), -3, "key 'marker.radius_px': expected a value > 0"),
        (("sync", "offset_s"), "soon", "key 'sync.offset_s': expected number or null"),
        (("robot",), "mars_rover", "key 'robot': unknown robot 'mars_rover'"),
    ],
)
def test_bad_drive_yaml_is_refused_with_file_and_key(tmp_path, key_path, value, expected):
    folder = write_drive_folder(tmp_path, "drive1", meta_with(key_path, value))
    with pytest.raises(PipelineError) as err:
        discover_drives(tmp_path, robots=repo_config()["robots"])
    assert expected in str(err.value)
    assert str(folder / "drive.yaml") in str(err.value)


def test_three_calibration_points_are_refused(tmp_path):
    meta = copy.deepcopy(MINIMAL_META)
    meta["calibration"] = {"image_points": [[0, 0], [1, 0], [0, 1]], "world_points": [[0, 0], [1, 0], [0, 1]]}
    write_drive_folder(tmp_path, "d", meta)
    with pytest.raises(PipelineError, match="calibration.image_points.*got 3"):
        discover_drives(tmp_path)


def test_not_yaml_names_the_line(tmp_path):
    folder = write_drive_folder(tmp_path, "d")
    (folder / "drive.yaml").write_text("robot: leo_rover\nmarker: [1, 2\n")
    with pytest.raises(PipelineError, match=r"drive.yaml: not valid YAML at line \d+"):
        discover_drives(tmp_path)


@pytest.mark.parametrize("name", ["bad name", "_hidden", "ü-drive", "-x"])
def test_bad_folder_name_is_refused(tmp_path, name):
    write_drive_folder(tmp_path, name)
    with pytest.raises(PipelineError, match=f"folder name '{name}' is not a valid drive_id"):
        discover_drives(tmp_path)


def test_video_and_log_counts(tmp_path):
    write_drive_folder(tmp_path, "novideo", video="")
    two = write_drive_folder(tmp_path, "twovideos")
    (two / "video.avi").write_bytes(b"")
    write_drive_folder(tmp_path, "nolog", wheel_log="")
    with pytest.raises(PipelineError) as err:
        discover_drives(tmp_path)
    text = str(err.value)
    assert "novideo: expected exactly one video" in text and "got none" in text
    assert "twovideos: expected exactly one video" in text and "got video.mp4, video.avi" in text
    assert "nolog: expected exactly one wheel log" in text


def test_all_bad_drives_are_listed_at_once(tmp_path):
    write_drive_folder(tmp_path, "a", meta_with(("marker", "frame"), "x"))
    write_drive_folder(tmp_path, "b", meta_with(("robot",), KeyError))
    write_drive_folder(tmp_path, "good")
    with pytest.raises(PipelineError) as err:
        discover_drives(tmp_path)
    assert "2 metadata problem(s)" in str(err.value)
    assert "a/drive.yaml" in str(err.value) and "b/drive.yaml" in str(err.value)


def test_discovery_finds_drives_and_log_kinds(tmp_path):
    write_drive_folder(tmp_path, "csv_drive")
    bag = write_drive_folder(tmp_path, "bag_drive", wheel_log="")
    (bag / "wheels").mkdir()
    (tmp_path / "not_a_drive").mkdir()
    drives = discover_drives(tmp_path)
    assert sorted(drives) == ["bag_drive", "csv_drive"]
    assert drives["bag_drive"].wheel_log_kind == "ros2"
    assert drives["csv_drive"].wheel_log_kind == "csv"


def test_load_drive_metadata_fills_defaults(tmp_path):
    folder = write_drive_folder(tmp_path, "d")
    meta = load_drive_metadata(folder / "drive.yaml", drive="d")
    assert meta["sync"]["offset_s"] is None


def test_read_yaml_on_binary_file(tmp_path):
    path = tmp_path / "drive.yaml"
    path.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(PipelineError, match="not valid YAML"):
        read_yaml(path)


def run_snakemake(args, raw, results):
    return subprocess.run([SNAKEMAKE, *args, "--config", f"raw_dir={raw}", f"results_dir={results}"],
                          cwd=REPO, capture_output=True, text=True, env=snakemake_env(), timeout=300)


def test_dry_run_plans_every_stage_for_every_drive(tmp_path):
    raw = tmp_path / "raw"
    write_drive_folder(raw, "alpha")
    write_drive_folder(raw, "beta")
    before = tree_checksums(raw)
    proc = run_snakemake(["-n"], raw, tmp_path / "results")
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout + proc.stderr
    for rule in ("track", "commanded", "sync", "trajectory", "slip", "fit", "simulate", "compare",
                 "plots", "drive_report", "recording", "study", "surface_fit", "surfaces", "fold_fit",
                 "predict"):
        assert f"rule {rule}:" in text
    assert "alpha/track.csv" in text and "beta/recording.rrd" in text
    assert tree_checksums(raw) == before


def test_snakemake_refuses_bad_metadata_before_any_job(tmp_path):
    raw = tmp_path / "raw"
    write_drive_folder(raw, "good")
    write_drive_folder(raw, "broken", meta_with(("marker", "center_px"), [1]))
    results = tmp_path / "results"
    proc = run_snakemake([], raw, results)
    assert proc.returncode != 0
    text = proc.stdout + proc.stderr
    assert "broken/drive.yaml: key 'marker.center_px': expected at least 2 items" in text
    assert not results.exists()


def test_study_is_a_reserved_name(tmp_path):
    write_drive_folder(tmp_path, "study")
    with pytest.raises(PipelineError, match="'study' is reserved"):
        discover_drives(tmp_path)


def test_slurm_executor_plans_the_same_workflow(tmp_path):
    """The SLURM executor plugin (from the lock) plans every job with its declared resources."""
    raw = tmp_path / "raw"
    write_drive_folder(raw, "alpha")
    proc = run_snakemake(["--executor", "slurm", "--jobs", "8", "-n", "--default-resources",
                          "slurm_account=lab", "slurm_partition=cpu"], raw, tmp_path / "results")
    assert proc.returncode == 0, proc.stderr[-2000:]
    text = proc.stdout + proc.stderr
    assert "rule track:" in text and "mem_mb=2000" in text and "runtime=60" in text


def test_params_from_section_takes_known_fields_and_coerces_numbers():
    from dataclasses import dataclass

    from pipeline.config import params_from_section

    @dataclass(frozen=True)
    class Tunables:
        window_s: float = 0.25
        order: int = 3
        enabled: bool = False
        mode: str = "a"

    got = params_from_section(Tunables, {"window_s": 1, "order": 4, "enabled": True, "other": 9},
                              mode="b")
    assert got == Tunables(window_s=1.0, order=4, enabled=True, mode="b")
    assert isinstance(got.window_s, float)
    assert params_from_section(Tunables, None) == Tunables()
