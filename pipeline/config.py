"""Loading and validating the workflow configuration and the drives' ``drive.yaml``.

Both are checked against JSON Schemas in ``config/schemas/``. Every violation is
reported with the file, the key path and what was expected; all of them at once.
"""
from __future__ import annotations

import copy
import math
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

if TYPE_CHECKING:
    import jsonschema  # imported where a schema is checked (0.2-0.5 s; most stages never need it)

from pipeline.errors import PipelineError
from pipeline.yaml_safe import read_yaml_file

SCHEMA_DIR = Path(__file__).resolve().parent.parent / "config" / "schemas"
CONFIG_SCHEMA = SCHEMA_DIR / "config.schema.yaml"
DRIVE_SCHEMA = SCHEMA_DIR / "drive.schema.yaml"


@lru_cache(maxsize=None)
def load_schema(path: Path) -> dict:
    with open(path, encoding="utf-8") as fh:
        return yaml.safe_load(fh)


def _key_path(error: jsonschema.ValidationError) -> str:
    return ".".join(str(p) for p in error.absolute_path) or "(top level)"


def _join(parent: str, child: str) -> str:
    return child if parent == "(top level)" else f"{parent}.{child}"


def describe_violation(error: jsonschema.ValidationError) -> tuple[str, str]:
    """Turn one schema violation into ``(key path, what was expected)``."""
    key = _key_path(error)
    schema = error.schema if isinstance(error.schema, dict) else {}
    if error.validator == "additionalProperties":
        allowed = sorted(schema.get("properties", {}))
        # YAML keys need not be strings (`? ` alone is a null key, `1:` an int): named as written by str
        unknown = sorted(str(k) for k in set(error.instance) - set(allowed))
        hint = f"allowed keys: {', '.join(allowed)}" if allowed else "no keys are allowed here"
        return _join(key, ",".join(unknown)), f"unknown key ({hint})"
    if error.validator == "required":
        missing = error.message.split("'")[1] if "'" in error.message else error.message
        return _join(key, missing), "missing required key"
    if error.validator == "type":
        expected = error.validator_value
        expected = " or ".join(expected) if isinstance(expected, list) else expected
        hint = ""
        if expected == "boolean" and isinstance(error.instance, str) and error.instance.lower() in ("true", "false"):
            # snakemake --config reads True/False as booleans, true/false as strings
            hint = f" (on the command line write --config {key}={error.instance.capitalize()})"
        return key, f"expected {expected}, got {type(error.instance).__name__} {error.instance!r}{hint}"
    if error.validator in ("minimum", "exclusiveMinimum", "maximum", "exclusiveMaximum"):
        op = {"minimum": ">=", "exclusiveMinimum": ">", "maximum": "<=", "exclusiveMaximum": "<"}
        return key, f"expected a value {op[error.validator]} {error.validator_value}, got {error.instance!r}"
    if error.validator in ("minItems", "maxItems"):
        word = "at least" if error.validator == "minItems" else "at most"
        return key, f"expected {word} {error.validator_value} items, got {len(error.instance)}"
    return key, error.message


def non_finite_numbers(document: Any, key: str = "(top level)") -> list[tuple[str, str]]:
    """Every NaN or infinite number in ``document`` as ``(key path, expectation)``.

    JSON Schema cannot say "finite": NaN passes every comparison's negation (``exclusiveMinimum``
    does not refuse it) and infinity passes every lower bound, so they are found here.
    """
    found: list[tuple[str, str]] = []
    if isinstance(document, float) and not math.isfinite(document):
        found.append((key, f"expected a finite number, got {document!r} (YAML's .nan / .inf "
                           f"are not measurements)"))
    elif isinstance(document, dict):
        for k, v in document.items():
            found += non_finite_numbers(v, _join(key, str(k)))
    elif isinstance(document, list):
        for i, v in enumerate(document):
            found += non_finite_numbers(v, _join(key, str(i)))
    return found


def schema_violations(document: Any, schema: dict) -> list[tuple[str, str]]:
    """All violations of ``schema`` by ``document`` as ``(key path, expectation)``, sorted by key.

    Non-finite numbers are reported as such (and their other, derived violations dropped).
    """
    bad_numbers = non_finite_numbers(document)
    bad_keys = {k for k, _ in bad_numbers}
    import jsonschema

    validator = jsonschema.Draft202012Validator(schema)
    found = [describe_violation(e) for e in validator.iter_errors(document)]
    found = [f for f in found if f[0] not in bad_keys] + bad_numbers
    return sorted(set(found))


def read_yaml(path: Path) -> Any:
    """Read a YAML file with the limits of :mod:`pipeline.yaml_safe` (size, aliases, duplicate keys).

    A file is parsed once per process while it is unchanged (planning asks for each drive.yaml
    several times); every call gets its own copy.

    Raises
    ------
    PipelineError
        Naming the file, with the line where the parser knows it, or the keys holding NaN or an
        infinity.
    """
    stat = Path(path).stat()
    key = (str(path), stat.st_ino, stat.st_mtime_ns, stat.st_size)
    return copy.deepcopy(_read_yaml_once(key))


@lru_cache(maxsize=256)
def _read_yaml_once(key: tuple) -> Any:
    document = read_yaml_file(key[0])
    # No NaN or infinity gets past reading, whoever reads (a stage CLI run by hand too).
    bad = non_finite_numbers(document)
    if bad:
        raise PipelineError("; ".join(f"key '{k}': {msg}" for k, msg in bad), file=key[0])
    return document


def _fill_defaults(document: dict, schema: dict) -> dict:
    """Fill schema defaults of missing keys of objects (recursively), returning a copy."""
    out = copy.deepcopy(document)
    for key, sub in schema.get("properties", {}).items():
        if key not in out and "default" in sub:
            out[key] = copy.deepcopy(sub["default"])
        if isinstance(out.get(key), dict) and sub.get("type") == "object":
            out[key] = _fill_defaults(out[key], sub)
    return out


# The coarse cross-correlation of the sync stage holds 2 max_offset_s / coarse_step_s lags (and the
# speeds on a grid as fine); 2e6 of them are ~16 MB per array, the defaults use 2000.
MAX_SYNC_GRID_POINTS = 2_000_000


def config_relations(config: dict) -> list[tuple[str, str]]:
    """Violations no single key's bound can express (a filled, schema-valid configuration)."""
    problems = []
    sync = config.get("sync") or {}
    if "max_offset_s" in sync and "coarse_step_s" in sync:
        n = 2.0 * sync["max_offset_s"] / sync["coarse_step_s"]
        if n > MAX_SYNC_GRID_POINTS:
            problems.append((
                "sync.coarse_step_s",
                f"2 max_offset_s / coarse_step_s = {n:.3g} grid points, more than "
                f"{MAX_SYNC_GRID_POINTS:,}; raise coarse_step_s to at least "
                f"{2.0 * sync['max_offset_s'] / MAX_SYNC_GRID_POINTS:.3g} s or lower max_offset_s"))
    return problems


def camera_matrix_problems(K: Any) -> list[tuple[str, str]]:
    """A pinhole matrix [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0, or what is wrong."""
    try:
        fx, fy, last = float(K[0][0]), float(K[1][1]), [float(v) for v in K[2]]
    except (TypeError, ValueError, IndexError):
        return []           # the schema reports the shape
    found = []
    if not (fx > 0 and fy > 0):
        found.append(("calibration.camera_matrix", f"expected focal lengths fx = [0][0] and "
                      f"fy = [1][1] > 0 px, got {fx!r} and {fy!r} (a pinhole matrix is "
                      f"[[fx, 0, cx], [0, fy, cy], [0, 0, 1]])"))
    if last != [0.0, 0.0, 1.0]:
        found.append(("calibration.camera_matrix", f"expected the last row [0, 0, 1], got {last}"))
    return found


def validate_config(config: dict, *, source: str = "config/config.yaml") -> dict:
    """Validate the workflow configuration and return it with defaults filled.

    Raises
    ------
    PipelineError
        Listing every violation with its key path.
    """
    schema = load_schema(CONFIG_SCHEMA)
    problems = schema_violations(config, schema)
    if not problems:
        problems = config_relations(_fill_defaults(config, schema))
    if problems:
        lines = "\n".join(f"  - key '{k}': {msg}" for k, msg in problems)
        raise PipelineError(f"invalid configuration:\n{lines}", file=source)
    return _fill_defaults(config, schema)


def check_directories(raw_dir: str | Path, results_dir: str | Path) -> None:
    """Refuse folder settings that would write into ``raw_dir`` or break the rule patterns.

    Both paths are compared after resolving symbolic links (relative paths are taken from the
    working directory, as Snakemake does).

    Raises
    ------
    PipelineError
        If ``results_dir`` is ``raw_dir``, lies inside it, or contains it; or if either path holds
        ``{`` or ``}`` (Snakemake would read them as wildcards).
    """
    for key, value in (("raw_dir", raw_dir), ("results_dir", results_dir)):
        if not str(value):
            raise PipelineError("the folder is empty; give a path", key=key)
        if "{" in str(value) or "}" in str(value):
            raise PipelineError(f"'{value}' contains '{{' or '}}', which Snakemake reads as a "
                                f"wildcard; rename the folder or choose another", key=key)
    raw, res = Path(raw_dir).resolve(), Path(results_dir).resolve()
    if raw == res:
        raise PipelineError(f"results_dir and raw_dir are the same folder ({raw}); the outputs would "
                            f"be written among the drives. Set results_dir to another folder, "
                            f"e.g. --config results_dir=results", key="results_dir")
    if raw in res.parents:
        raise PipelineError(f"results_dir {res} is inside raw_dir {raw}; raw_dir is never written "
                            f"to. Set results_dir to a folder outside it", key="results_dir")
    if res in raw.parents:
        raise PipelineError(f"raw_dir {raw} is inside results_dir {res}; outputs and drives must "
                            f"not mix. Move the drives or set results_dir elsewhere", key="raw_dir")


def validate_drive_metadata(meta: Any, *, path: Path, drive: str,
                            robots: dict | None = None) -> list[str]:
    """Check one ``drive.yaml`` document; return the list of problems (empty if fine).

    Each problem is one line naming the file and the key path.
    """
    if not isinstance(meta, dict):
        return [f"{path}: expected a mapping of keys (robot, calibration, marker, ...), "
                f"got {type(meta).__name__}"]
    problems = [f"{path}: key '{k}': {msg}"
                for k, msg in schema_violations(meta, load_schema(DRIVE_SCHEMA))]
    if robots is not None and isinstance(meta.get("robot"), str) and meta["robot"] not in robots:
        problems.append(f"{path}: key 'robot': unknown robot '{meta['robot']}' "
                        f"(robots in the config: {', '.join(sorted(robots))})")
    cal = meta.get("calibration")
    if isinstance(cal, dict) and cal.get("camera_matrix") is not None and not problems:
        problems += [f"{path}: key '{k}': {msg}" for k, msg in camera_matrix_problems(cal["camera_matrix"])]
    if isinstance(cal, dict) and isinstance(cal.get("image_points"), list) \
            and isinstance(cal.get("world_points"), list):
        n_img, n_world = len(cal["image_points"]), len(cal["world_points"])
        if n_img != n_world:
            problems.append(f"{path}: key 'calibration.world_points': expected {n_img} points "
                            f"(as many as image_points), got {n_world}")
        elif n_img == 3:
            problems.append(f"{path}: key 'calibration.image_points': expected 2 points (scale "
                            f"stick) or at least 4 (homography), got 3")
    return problems


def params_from_section(cls, section, **extra):
    """Build the frozen tunables dataclass ``cls`` from a validated config section.

    Keys of ``section`` that are fields of ``cls`` are taken (others ignored: the schema has
    already refused unknown keys), numbers coerced to the type of the field's default (an
    integer ``0.5``-style YAML value stays a float, ``4`` becomes ``4.0`` where a float is
    expected); ``extra`` fields (e.g. renamed keys from another section) are added as given.
    """
    from dataclasses import fields

    kwargs = {}
    for f in fields(cls):
        if f.name not in (section or {}):
            continue
        value, default = section[f.name], getattr(cls, f.name, None)
        if isinstance(default, (int, float)) and not isinstance(default, bool) \
                and isinstance(value, (int, float)) and not isinstance(value, bool):
            value = type(default)(value)
        kwargs[f.name] = value
    kwargs.update(extra)
    return cls(**kwargs)


def load_drive_metadata(path: Path, *, drive: str, robots: dict | None = None) -> dict:
    """Read and validate one ``drive.yaml``; return it with defaults filled.

    Raises
    ------
    PipelineError
        If the file is not YAML or breaks the schema.
    """
    meta = read_yaml(path)
    problems = validate_drive_metadata(meta, path=path, drive=drive, robots=robots)
    if problems:
        raise PipelineError("invalid drive metadata:\n  - " + "\n  - ".join(problems),
                            drive=drive, file=path)
    meta = _fill_defaults(meta, load_schema(DRIVE_SCHEMA))
    meta.setdefault("sync", {}).setdefault("offset_s", None)
    return meta
