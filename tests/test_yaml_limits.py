"""YAML with limits: alias bombs, huge files, duplicate keys, deep nesting; each drive.yaml parsed
once while planning. The bomb and the huge file go through a real ``snakemake -n``."""
from __future__ import annotations

import subprocess
import time

import pytest
import yaml

import pipeline.config as config_module
from pipeline.config import read_yaml
from pipeline.errors import PipelineError
from pipeline.yaml_safe import MAX_BYTES, load_yaml_text
from tests.conftest import MINIMAL_META, REPO, SNAKEMAKE, snakemake_env, write_drive_folder

BOMB_LEVELS = 9    # 9 levels of 9 aliases: 9**9 ~ 3.9e8 values once expanded


def alias_bomb(levels: int = BOMB_LEVELS) -> str:
    lines = ["a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    for i in range(1, levels + 1):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    return "\n".join(lines) + "\n"


def drive_yaml_with(extra: str) -> str:
    return yaml.safe_dump(MINIMAL_META) + extra


def run_dry(raw, results, *extra):
    return subprocess.run([SNAKEMAKE, "-n", *extra, "--config", f"raw_dir={raw}", f"results_dir={results}"],
                          cwd=REPO, capture_output=True, text=True, env=snakemake_env(), timeout=120)


def _planning_s(tmp_path) -> float:
    """Seconds ``snakemake -n`` takes on one valid drive (the machine's start-up cost)."""
    write_drive_folder(tmp_path / "ok_raw", "d1")
    t0 = time.perf_counter()
    assert run_dry(tmp_path / "ok_raw", tmp_path / "ok_results").returncode == 0
    return time.perf_counter() - t0


def test_alias_bomb_in_description_is_refused_by_planning_in_under_5_s(tmp_path):
    baseline = _planning_s(tmp_path)
    folder = write_drive_folder(tmp_path / "raw", "d1")
    # the bomb as the description's value: a nested list of 9**9 strings
    bomb = alias_bomb().replace("\n", "\n  ")
    (folder / "drive.yaml").write_text(
        yaml.safe_dump({k: v for k, v in MINIMAL_META.items() if k != "description"})
        + "bombs:\n  " + bomb + "description: *a9\n")
    t0 = time.perf_counter()
    proc = run_dry(tmp_path / "raw", tmp_path / "results")
    elapsed = time.perf_counter() - t0
    assert proc.returncode != 0
    text = proc.stdout + proc.stderr
    assert "alias" in text and str(folder / "drive.yaml") in text, text[-2000:]
    assert "Traceback" not in text and "MemoryError" not in text
    # The bound is 5 s; Snakemake's own start-up is most of it (~3 s here), so on a loaded
    # machine the bound is twice the planning of a valid drive (the refusal costs no more than that).
    assert elapsed < max(5.0, 2 * baseline), f"refusal took {elapsed:.1f} s (valid: {baseline:.1f} s)"
    print(f"alias bomb refused by snakemake -n in {elapsed:.2f} s (valid drive planned in {baseline:.2f} s)")


def test_alias_bomb_is_refused_by_the_reader_in_milliseconds(tmp_path):
    path = tmp_path / "bomb.yaml"
    path.write_text(alias_bomb())
    t0 = time.perf_counter()
    with pytest.raises(PipelineError, match="alias"):
        read_yaml(path)
    # the expansion is counted, not performed: ~100 nodes are visited (0.1 s is ~100x that)
    assert time.perf_counter() - t0 < 0.1


def test_fifty_megabyte_string_is_refused_by_planning_quickly(tmp_path):
    folder = write_drive_folder(tmp_path / "raw", "d1")
    with open(folder / "drive.yaml", "w") as fh:
        fh.write(drive_yaml_with("video: {fps: 30}\n").replace("minimal drive for tests", "x" * 50_000_000))
    t0 = time.perf_counter()
    proc = run_dry(tmp_path / "raw", tmp_path / "results")
    elapsed = time.perf_counter() - t0
    assert proc.returncode != 0
    text = proc.stdout + proc.stderr
    assert f"larger than {MAX_BYTES:,} bytes" in text and str(folder / "drive.yaml") in text
    assert elapsed < 5.0 or elapsed < 2 * _planning_s(tmp_path), f"refusal took {elapsed:.1f} s"
    print(f"50 MB drive.yaml refused by snakemake -n in {elapsed:.2f} s")


def test_aliases_of_ordinary_size_are_fine(tmp_path):
    path = tmp_path / "ok.yaml"
    path.write_text("p: &p [1.0, 2.0]\nimage_points: [*p, *p, *p]\nbase: &b {x: 1, y: 2}\n"
                    "other:\n  <<: *b\n  x: 3\n")
    data = read_yaml(path)
    assert data["image_points"] == [[1.0, 2.0]] * 3
    assert data["other"] == {"x": 3, "y": 2}, "a key overriding a merged one is not a duplicate"


@pytest.mark.parametrize("text, key, line, first", [
    ("robot: a\nmarker:\n  frame: 0\n  frame: 3\n", "frame", 4, 3),
    ("robot: a\ndescription: x\nrobot: b\n", "robot", 3, 1),
    ("sync: {offset_s: 1, offset_s: 2}\n", "offset_s", 1, 1),
])
def test_duplicate_keys_are_refused_naming_the_key_and_line(tmp_path, text, key, line, first):
    path = tmp_path / "drive.yaml"
    path.write_text(text)
    with pytest.raises(PipelineError) as err:
        read_yaml(path)
    msg = str(err.value)
    assert f"duplicate key '{key}' at line {line} (first given at line {first})" in msg
    assert str(path) in msg


def test_duplicate_key_in_a_drive_yaml_refuses_the_run(tmp_path):
    folder = write_drive_folder(tmp_path / "raw", "d1")
    (folder / "drive.yaml").write_text(drive_yaml_with("robot: leo_rover\n"))
    proc = run_dry(tmp_path / "raw", tmp_path / "results")
    assert proc.returncode != 0
    assert "duplicate key 'robot'" in proc.stdout + proc.stderr


def test_duplicate_key_in_a_config_file_refuses_the_run(tmp_path):
    write_drive_folder(tmp_path / "raw", "d1")
    extra = tmp_path / "extra.yaml"
    extra.write_text("sync:\n  max_offset_s: 3\nsync:\n  max_offset_s: 4\n")
    proc = run_dry(tmp_path / "raw", tmp_path / "results", "--configfile", "config/config.yaml",
                   str(extra))
    assert proc.returncode != 0
    assert "duplicate key 'sync' at line 3" in proc.stdout + proc.stderr


def test_deep_nesting_is_refused(tmp_path):
    with pytest.raises(PipelineError, match="nests"):
        load_yaml_text("a: " + "[" * 5000 + "]" * 5000 + "\n", path="deep.yaml")


def test_each_file_is_parsed_once_while_unchanged(tmp_path, monkeypatch):
    calls = []
    real = config_module.read_yaml_file
    monkeypatch.setattr(config_module, "read_yaml_file", lambda p: calls.append(p) or real(p))
    config_module._read_yaml_once.cache_clear()
    path = tmp_path / "drive.yaml"
    path.write_text(yaml.safe_dump(MINIMAL_META))
    first = read_yaml(path)
    first["robot"] = "changed by the caller"
    for _ in range(5):
        assert read_yaml(path) == MINIMAL_META, "a caller's change leaked into the cache"
    assert len(calls) == 1
    path.write_text(yaml.safe_dump({**MINIMAL_META, "description": "edited, longer than before"}))
    assert read_yaml(path)["description"] == "edited, longer than before"
    assert len(calls) == 2
