"""Numbers at the schema: NaN, infinities and absurd magnitudes refused with file and key, for every
numeric key of drive.yaml and of the configuration; limits no single key can state (the sync grid,
the camera matrix, a marker larger than the image)."""
from __future__ import annotations

import copy
import math
import shutil
import subprocess

import pytest
import yaml
from hypothesis import given, settings, strategies as st

from pipeline.config import (CONFIG_SCHEMA, DRIVE_SCHEMA, load_schema, validate_config,
                             validate_drive_metadata)
from pipeline.drives import discover_drives
from pipeline.errors import PipelineError
from tests.conftest import MINIMAL_META, REPO, TINY_DRIVE, VENV_BIN, write_drive_folder

# A drive.yaml with every optional numeric section present, so that every key path exists.
FULL_META = copy.deepcopy(MINIMAL_META)
FULL_META.update({
    "video": {"fps": 30.0},
    "encoder": {"ticks_per_rev": 1024, "counter_bits": 16},
    "sync": {"offset_s": 0.5},
})
FULL_META["calibration"].update({
    "camera_matrix": [[500.0, 0.0, 160.0], [0.0, 500.0, 120.0], [0.0, 0.0, 1.0]],
    "dist_coeffs": [0.0, 0.0, 0.0, 0.0],
})


def repo_config() -> dict:
    config = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    config["robots"]["leo_rover"].update(yaw_inertia_kgm2=0.5, com_x_m=0.0, com_y_m=0.0,
                                         ticks_per_rev=1024)
    return config


def numeric_leaves(schema: dict, root: dict, path: tuple = ()):
    """``(key path, sub-schema)`` of every number or integer a document of ``schema`` may hold."""
    if "$ref" in schema:
        node = root
        for part in schema["$ref"].lstrip("#/").split("/"):
            node = node[part]
        schema = {**node, **{k: v for k, v in schema.items() if k != "$ref"}}
    types = schema.get("type")
    types = types if isinstance(types, list) else [types]
    if "number" in types or "integer" in types:
        yield path, schema
    for key, sub in schema.get("properties", {}).items():
        yield from numeric_leaves(sub, root, path + (key,))
    if isinstance(schema.get("additionalProperties"), dict):      # robots: {<name>: {...}}, tags: {<id>: [x, y]}
        name = "leo_rover" if path == ("robots",) else "7"
        yield from numeric_leaves(schema["additionalProperties"], root, path + (name,))
    if isinstance(schema.get("items"), dict):
        yield from numeric_leaves(schema["items"], root, path + (0,))


DRIVE_LEAVES = list(numeric_leaves(load_schema(DRIVE_SCHEMA), load_schema(DRIVE_SCHEMA)))
CONFIG_LEAVES = list(numeric_leaves(load_schema(CONFIG_SCHEMA), load_schema(CONFIG_SCHEMA)))


def key_of(path: tuple) -> str:
    return ".".join(str(p) for p in path)


def with_value(document: dict, path: tuple, value) -> dict:
    doc = copy.deepcopy(document)
    node = doc
    for part, following in zip(path[:-1], path[1:]):
        if isinstance(part, int):
            node = node[part]
        else:
            node = node.setdefault(part, [] if isinstance(following, int) else {})
        if isinstance(node, list):
            node.extend([0.0] * (2 - len(node)))   # a missing point: [0, 0]
    node[path[-1]] = value
    return doc


def absurd(sub: dict, sign: int = 1):
    return sign * 10 ** 30 if sub.get("type") == "integer" else sign * 1e300


def test_the_walk_finds_the_numeric_keys():
    keys = {key_of(p) for p, _ in DRIVE_LEAVES}
    assert {"marker.radius_px", "video.fps", "calibration.world_points.0.0",
            "calibration.camera_matrix.0.0", "sync.offset_s", "encoder.ticks_per_rev"} <= keys
    keys = {key_of(p) for p, _ in CONFIG_LEAVES}
    assert {"robots.leo_rover.weight_N", "sync.coarse_step_s", "model.rk4_step_s",
            "tracking.search_radius_px"} <= keys
    assert len(CONFIG_LEAVES) > 40


@pytest.mark.parametrize("path, sub", DRIVE_LEAVES + CONFIG_LEAVES, ids=lambda x: key_of(x) if isinstance(x, tuple) else "")
def test_every_numeric_key_has_both_bounds(path, sub):
    """A number without an upper bound lets 1e300 through to an allocation; add `maximum:`."""
    assert "maximum" in sub or "exclusiveMaximum" in sub, f"schema key {key_of(path)} has no maximum"
    assert "minimum" in sub or "exclusiveMinimum" in sub or "enum" in sub, \
        f"schema key {key_of(path)} has no minimum"


def test_the_full_documents_are_valid(tmp_path):
    assert validate_drive_metadata(FULL_META, path=tmp_path / "drive.yaml", drive="d") == []
    validate_config(repo_config())


@pytest.mark.parametrize("path, sub", DRIVE_LEAVES, ids=lambda x: key_of(x) if isinstance(x, tuple) else "")
@pytest.mark.parametrize("bad", ["nan", "inf", "-inf", "huge", "-huge"])
def test_drive_yaml_refuses_nan_inf_and_absurd_values(tmp_path, path, sub, bad):
    value = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf,
             "huge": absurd(sub), "-huge": absurd(sub, -1)}[bad]
    if bad == "-huge" and not ("minimum" in sub or "exclusiveMinimum" in sub):
        pytest.skip("no lower bound")
    problems = validate_drive_metadata(with_value(FULL_META, path, value),
                                       path=tmp_path / "drive.yaml", drive="d")
    key = key_of(path)
    assert any(f"key '{key}'" in p and str(tmp_path / "drive.yaml") in p for p in problems), problems
    if bad in ("nan", "inf", "-inf"):
        assert any("finite" in p for p in problems), problems


@pytest.mark.parametrize("path, sub", CONFIG_LEAVES, ids=lambda x: key_of(x) if isinstance(x, tuple) else "")
@pytest.mark.parametrize("bad", ["nan", "inf", "-inf", "huge"])
def test_config_refuses_nan_inf_and_absurd_values(path, sub, bad):
    value = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf, "huge": absurd(sub)}[bad]
    with pytest.raises(PipelineError) as err:
        validate_config(with_value(repo_config(), path, value))
    assert f"key '{key_of(path)}'" in str(err.value)
    assert "config/config.yaml" in str(err.value)


@settings(max_examples=60, deadline=None)
@given(value=st.floats(allow_nan=True, allow_infinity=True))
def test_radius_px_accepted_exactly_when_finite_and_in_range(value):
    problems = validate_drive_metadata(with_value(FULL_META, ("marker", "radius_px"), value),
                                       path="drive.yaml", drive="d")
    assert (problems == []) == (math.isfinite(value) and 0 < value <= 5000)


@settings(max_examples=60, deadline=None)
@given(value=st.floats(allow_nan=True, allow_infinity=True))
def test_sync_offset_accepted_exactly_when_finite_and_within_a_day(value):
    problems = validate_drive_metadata(with_value(FULL_META, ("sync", "offset_s"), value),
                                       path="drive.yaml", drive="d")
    assert (problems == []) == (math.isfinite(value) and abs(value) <= 86400)


@pytest.mark.parametrize("text, key", [
    ("radius_px: .nan", "marker.radius_px"), ("radius_px: .inf", "marker.radius_px"),
    ("radius_px: 1.0e+6", "marker.radius_px"),
])
def test_yaml_nan_reaches_discovery_as_a_named_refusal(tmp_path, text, key):
    folder = write_drive_folder(tmp_path, "d1")
    yaml_text = (folder / "drive.yaml").read_text().replace("radius_px: 5", text)
    assert text in yaml_text
    (folder / "drive.yaml").write_text(yaml_text)
    with pytest.raises(PipelineError) as err:
        discover_drives(tmp_path)
    assert f"key '{key}'" in str(err.value) and str(folder / "drive.yaml") in str(err.value)


def test_sync_grid_too_fine_is_refused_with_the_fix():
    config = repo_config()
    config["sync"].update(max_offset_s=86400, coarse_step_s=0.01)
    with pytest.raises(PipelineError, match=r"sync.coarse_step_s.*raise coarse_step_s to at least 0.0864"):
        validate_config(config)
    config["sync"]["coarse_step_s"] = 1e-9
    with pytest.raises(PipelineError, match=r"sync.coarse_step_s': expected a value >= 0.0001"):
        validate_config(config)


@pytest.mark.parametrize("matrix, expected", [
    ([[0, 0, 0], [0, 0, 0], [0, 0, 0]], "focal lengths"),
    ([[500, 0, 160], [0, -500, 120], [0, 0, 1]], "focal lengths"),
    ([[500, 0, 160], [0, 500, 120], [0, 0, 2]], "last row"),
])
def test_degenerate_camera_matrix_is_refused(matrix, expected):
    meta = with_value(FULL_META, ("calibration", "camera_matrix"), matrix)
    problems = validate_drive_metadata(meta, path="drive.yaml", drive="d")
    assert any("calibration.camera_matrix" in p and expected in p for p in problems), problems


def test_marker_larger_than_the_image_is_refused_by_the_track_stage(tmp_path, tiny_drive_source):
    drive = tmp_path / TINY_DRIVE
    shutil.copytree(tiny_drive_source, drive)
    meta = yaml.safe_load((drive / "drive.yaml").read_text())
    meta["marker"]["radius_px"] = 400.0          # the tiny video is 320x240
    (drive / "drive.yaml").chmod(0o644)
    (drive / "drive.yaml").write_text(yaml.safe_dump(meta))
    proc = subprocess.run(
        [str(VENV_BIN / "python"), "-m", "pipeline.track",
         "--drive", TINY_DRIVE, "--params", "{}", "--meta", str(drive / "drive.yaml"),
         "--video", str(drive / "video.mp4"), "--out-track", str(tmp_path / "track.csv"),
         "--out-tracker-text", str(tmp_path / "track.txt")],
        cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert "marker.radius_px" in proc.stderr and "320x240" in proc.stderr
    assert not (tmp_path / "track.csv").exists()


@pytest.mark.parametrize("value", [".nan", ".inf", "-.inf"])
def test_a_stage_run_by_hand_refuses_nan_in_drive_yaml_in_one_line(tmp_path, tiny_drive_source, value):
    """Discovery refuses it before a run; a stage CLI run by hand must too (it was a traceback)."""
    text = (tiny_drive_source / "drive.yaml").read_text()
    meta = tmp_path / "drive.yaml"
    meta.write_text(text.replace("radius_px: ", f"radius_px: {value} # was ", 1))
    proc = subprocess.run(
        [str(VENV_BIN / "python"), "-m", "pipeline.track", "--drive", TINY_DRIVE, "--params", "{}",
         "--meta", str(meta), "--video", str(tiny_drive_source / "video.mp4"),
         "--out-track", str(tmp_path / "track.csv"), "--out-tracker-text", str(tmp_path / "t.txt")],
        cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    line = proc.stderr.strip().splitlines()[-1]
    assert f"file {meta}: key 'marker.radius_px': expected a finite number" in line, line
    assert not (tmp_path / "track.csv").exists()


def test_a_tape_measured_marker_place_reaches_the_drive_and_a_bad_one_is_refused(tmp_path):
    """marker.body_xy_m (docs/formats.md): two numbers within 10 m, its uncertainty > 0 (default 5 mm)."""
    meta = copy.deepcopy(MINIMAL_META)
    meta["marker"]["body_xy_m"] = [-0.031, 0.002]
    write_drive_folder(tmp_path / "raw", "d1", meta)
    d = discover_drives(tmp_path / "raw")["d1"]
    assert (d.marker_body_xy_m, d.marker_body_xy_uncertainty_m) == ((-0.031, 0.002), 0.005)
    # one default everywhere: drive discovery, the models' DriveData and the schema users read
    from pipeline.drives import TAPE_UNCERTAINTY_M
    from pipeline.models.base import DriveData
    schema = load_schema(DRIVE_SCHEMA)
    assert schema["properties"]["marker"]["properties"]["body_xy_uncertainty_m"]["default"] == TAPE_UNCERTAINTY_M
    assert DriveData.__dataclass_fields__["marker_body_xy_uncertainty_m"].default == TAPE_UNCERTAINTY_M
    assert discover_drives(tmp_path / "raw").keys() == {"d1"}
    for bad, key in (([0.1], "marker.body_xy_m"), ([0.1, 0.2, 0.3], "marker.body_xy_m"),
                     ("0.1, 0.2", "marker.body_xy_m"), (0.0, "marker.body_xy_uncertainty_m")):
        m = copy.deepcopy(meta)
        m["marker"][key.split(".")[1]] = bad
        problems = validate_drive_metadata(m, path=tmp_path / "drive.yaml", drive="d")
        assert any(f"key '{key}'" in p for p in problems), (bad, problems)
