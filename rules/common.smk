# Helpers shared by the rules: validated config, drive discovery, parameters for the stage CLIs.
import json
import os
import shlex
import sys
from pathlib import Path

from snakemake.exceptions import WorkflowError

sys.path.insert(0, workflow.basedir)
os.environ["PYTHONPATH"] = os.pathsep.join(
    p for p in (workflow.basedir, os.environ.get("PYTHONPATH", "")) if p
)

from pipeline.config import check_directories, read_yaml, validate_config
from pipeline.drives import DRIVE_ID_PATTERN, STUDY_DIR, discover_drives
from pipeline.errors import PipelineError
from pipeline.results_lock import claim_results_dir

# Stage commands run `python -m pipeline.<stage>` with the interpreter running this workflow.
os.environ["PATH"] = os.pathsep.join((os.path.dirname(sys.executable), os.environ.get("PATH", "")))


try:
    for configfile in workflow.configfiles:  # Snakemake read them; refuse duplicate keys, alias bombs
        read_yaml(Path(configfile))
    config = validate_config(config)
    check_directories(config["raw_dir"], config["results_dir"])
    DRIVES = discover_drives(Path(config["raw_dir"]), robots=config["robots"])
    if not DRIVES:
        raise PipelineError("no drives found: a drive is a folder holding a drive.yaml "
                            "(docs/formats.md); check raw_dir", file=config["raw_dir"], key="raw_dir")
    if workflow.is_main_process:  # cluster jobs re-read this file; the submitting process holds the lock
        RESULTS_CLAIM = claim_results_dir(config["results_dir"])
except PipelineError as exc:
    # the user's mistake, not the workflow's: one message, no Snakemake traceback around it
    print(f"slipstudy error: {exc.describe()}", file=sys.stderr)
    sys.exit(1)

RAW = config["raw_dir"]
RES = config["results_dir"]
DRIVE_IDS = sorted(DRIVES)

# How a rule's command starts its stage: `python -m pipeline.<stage>`, or with `fork_server: true`
# `python -m pipeline.launch pipeline.<stage>`, which hands the job to the workflow's fork server
# (pipeline.forkserver: started in onstart on local runs only, stopped in onsuccess/onerror) and
# runs the stage in its own process when there is none (a cluster node).
STAGE = "python -m pipeline.launch " if config["fork_server"] else "python -m "
FORK_SERVER = []

# Which ready job runs first (Snakemake's `priority:`, higher first; default 0). The study-level joint
# fits (surface_fit, fold_fit) wait for every drive of a robot/surface and are the longest jobs, so
# the stages they read (track ... trajectory) and the fits themselves go first; the per-drive torque
# fit next (every drive's figures wait for it); figures, recordings and pages last.
PRIORITY_JOINT_FIT_PATH = 20
PRIORITY_DRIVE_FIT = 10


def start_fork_server():
    """onstart: the fork server for this run's local jobs (its socket named in the jobs' environment)."""
    if config["fork_server"] and workflow.local_exec and workflow.is_main_process:
        from pipeline import forkserver

        proc, path = forkserver.start()
        FORK_SERVER.append((proc, path))
        os.environ[forkserver.SOCKET_ENV] = path


def stop_fork_server():
    """onsuccess/onerror: end the fork server (it waits for its jobs) and remove its folder."""
    from pipeline import forkserver

    while FORK_SERVER:
        forkserver.stop(*FORK_SERVER.pop())
        os.environ.pop(forkserver.SOCKET_ENV, None)


# "study" is the study-level folder of results_dir, never a drive (discovery refuses it).
wildcard_constraints:
    drive=f"(?!{STUDY_DIR}(?![A-Za-z0-9_-])){DRIVE_ID_PATTERN.pattern}",


def out(name):
    """Path pattern of a per-drive output."""
    return f"{RES}/{{drive}}/{name}"


def log_of(rule_name):
    return f"{RES}/{{drive}}/logs/{rule_name}.log"


def bench_of(rule_name):
    return f"{RES}/{{drive}}/benchmarks/{rule_name}.tsv"


def drive_of(wildcards):
    try:
        return DRIVES[wildcards.drive]
    except KeyError:
        raise WorkflowError(
            f"no drive '{wildcards.drive}' in {RAW} (drives found: {', '.join(DRIVE_IDS) or 'none'})"
        ) from None


def meta_of(wildcards):
    return str(drive_of(wildcards).meta_path)


def video_of(wildcards):
    return str(drive_of(wildcards).video)


def robot_of(drive_id):
    """The config entry of a drive's robot (drive.yaml ``robot``)."""
    return config["robots"][DRIVES[drive_id].robot]


def model_applies(drive_id):
    """The paper's skid-steer model (fit, simulate, compare) applies to the drive's robot."""
    return robot_of(drive_id).get("kinematics", "skid_steer") == "skid_steer"


def measured_inputs(wildcards):
    """The motion source of a drive (pipeline.motion): the video track, motion.csv or the bag."""
    d = drive_of(wildcards)
    if d.motion_file is not None:
        return {"motion_file": str(d.motion_file)}
    if d.motion_topic:
        return {"bag": str(d.wheel_log)}
    return {"track": f"{RES}/{wildcards.drive}/track.csv"}


def measured_args(wildcards, input):
    key = next(k for k in ("motion_file", "bag", "track") if k in input.keys())
    return f"--{key.replace('_', '-')} {shlex.quote(str(input[key]))}"


def has_validation(d):
    """validation.json: against truth (synthetic) or, with a video and a motion source, the video
    against the motion source (the reference)."""
    return d.truth_dir is not None or (d.video is not None and d.motion_source == "capture")


def validation_inputs(wildcards):
    """truth/ and, with a video beside a motion source, the reference and the wheels."""
    d = drive_of(wildcards)
    extra = {} if d.truth_dir is None else {"truth": str(d.truth_dir)}
    if d.video is not None and d.motion_source == "capture":
        extra["measured"] = f"{RES}/{wildcards.drive}/measured.csv"
        extra["commanded"] = f"{RES}/{wildcards.drive}/commanded.csv"
    return extra


def video_reference_inputs(wildcards):
    """A video beside a motion source: validation.json holds the video -> motion clock offset."""
    d = drive_of(wildcards)
    if d.video is not None and d.motion_source == "capture":
        return {"validation": f"{RES}/{wildcards.drive}/validation.json"}
    return {}


def video_inputs(wildcards):
    """The video and its track, for a drive that has a video."""
    d = drive_of(wildcards)
    if d.video is None:
        return {}
    return {"video": str(d.video), "track": f"{RES}/{wildcards.drive}/track.csv"}


def paper_model_inputs(wildcards):
    """simulation.csv and comparison.json where the paper's model applies."""
    if not model_applies(wildcards.drive):
        return {}
    return {"simulation": f"{RES}/{wildcards.drive}/simulation.csv",
            "comparison": f"{RES}/{wildcards.drive}/comparison.json"}


def optional_file_args(*keys):
    """A params function: ``--key path`` for each of ``keys`` among the rule's inputs."""

    def build(wildcards, input):
        return " ".join(f"--{k.replace('_', '-')} {shlex.quote(str(input[k]))}"
                        for k in keys if k in input.keys())

    return build


def wheel_log_of(wildcards):
    return str(drive_of(wildcards).wheel_log)


def tracker_file_of(wildcards):
    return str(drive_of(wildcards).tracker_file)


def truth_of(wildcards):
    return str(drive_of(wildcards).truth_dir)


def params_of(*sections, robot=False):
    """A params function giving the stage its config sections (and robot) as one JSON string."""

    def build(wildcards):
        payload = {s: config[s] for s in sections}
        if robot:
            name = read_yaml(meta_of(wildcards))["robot"]  # parsed once (cached), checked by discovery
            payload["robot"] = dict(config["robots"][name], name=name)
        return json.dumps(payload, sort_keys=True)

    return build


# Figures of a drive (`plots/` in docs/formats.md, "Results"), with the paper figure each reproduces.
PLOTS = {
    "fig05_distance": "Distance from the wheels vs the tracked point over time (paper Fig. 5)",
    "fig06_velocity": "Velocity from the wheels vs tracked, whole run (paper Fig. 6)",
    "fig07_velocity_first_phase": "Velocity from the wheels vs tracked, first phase (paper Fig. 7)",
    "fig08_velocity_last_phase": "Velocity from the wheels vs tracked, last phase (paper Fig. 8)",
    "fig09_trajectory": "Trajectory in the plane: tracked point, wheel tracks (paper Fig. 9)",
    "fig10_torque": "Fitted effective drive torque course (paper Fig. 10)",
    "fig11_velocity_sim": "Goodness of fit: velocity tracked vs simulated (paper Fig. 11)",
    "fig12_distance_sim": "Goodness of fit: distance tracked vs simulated (paper Fig. 12)",
    "slip_ratio": "Slip ratio over time, coloured by phase",
    "wheel_forces": "Per-wheel longitudinal forces of the simulation",
    "prediction": "The drive predicted by each model from its wheel log (fitted on the other drives)",
}


def drive_targets(drive_id):
    d = DRIVES[drive_id]
    names = ["measured.csv", "trajectory.csv", "trajectory.json", "commanded.csv", "sync.json",
             "slip.csv", "slip.json", "fit.json", "report.html", "recording.rrd"]
    if d.video is not None:
        names += ["track.csv", "track.json"]
    names += ["prediction.csv", "prediction.json"]
    if model_applies(drive_id):
        names += ["simulation.csv", "comparison.json"]
    if d.motion_has_heading:   # motion capture with a heading: the kinematic calibration
        names.append("kinematic.json")
    names += [f"plots/{p}.png" for p in PLOTS]
    if d.tracker_file is not None:
        names.append("tracker_comparison.json")
    if has_validation(d):
        names.append("validation.json")
    return [f"{RES}/{drive_id}/{n}" for n in names]


def all_targets():
    targets = [t for d in DRIVE_IDS for t in drive_targets(d)]
    if DRIVE_IDS:
        targets += [f"{RES}/study/summary.csv", f"{RES}/study/report.html",
                    f"{RES}/study/odometry.json", f"{RES}/study/surfaces.json",
                    f"{RES}/study/prediction.csv"]
    return targets


# Stage JSONs carrying `checks` (docs/formats.md), in stage order; track.json only with a video.
CHECKS_FILES = ("track.json", "sync.json", "trajectory.json", "slip.json", "fit.json", "comparison.json")


def checks_inputs(wildcards, upto="slip.json"):
    """The drive's stage JSONs with checks, up to and including ``upto``."""
    d = drive_of(wildcards)
    names = CHECKS_FILES[: CHECKS_FILES.index(upto) + 1]
    return [f"{RES}/{wildcards.drive}/{n}" for n in names
            if n != "track.json" or getattr(d, "video", None) is not None]


def optional_inputs(wildcards):
    d = drive_of(wildcards)
    extra = {}
    if has_validation(d):
        extra["validation"] = f"{RES}/{wildcards.drive}/validation.json"
    if d.tracker_file is not None:
        extra["tracker_comparison"] = f"{RES}/{wildcards.drive}/tracker_comparison.json"
    if getattr(d, "video", None) is not None:
        extra["track_json"] = f"{RES}/{wildcards.drive}/track.json"
    if d.motion_has_heading:
        extra["kinematic"] = f"{RES}/{wildcards.drive}/kinematic.json"
    return extra


def optional_args(wildcards, input, keys=("validation", "tracker_comparison", "track_json", "kinematic")):
    """Shell arguments for the optional inputs, every path quoted (it goes into a shell command)."""
    return " ".join(
        f"--{k.replace('_', '-')} {shlex.quote(str(input[k]))}"
        for k in keys
        if k in input.keys()
    )


def uncertainty_inputs(wildcards):
    """sync.json and (with the video as the motion source) track.json: the slip stage propagates
    their uncertainties."""
    extra = {"sync": f"{RES}/{wildcards.drive}/sync.json"}
    if drive_of(wildcards).motion_source == "video":
        extra["track_json"] = f"{RES}/{wildcards.drive}/track.json"
    return extra


def study_inputs(wildcards):
    files = {}
    for d in DRIVE_IDS:
        names = ("sync.json", "trajectory.json", "slip.json", "fit.json", "prediction.json", "report.html")
        names += ("comparison.json",) if model_applies(d) else ()
        for name in names:
            files[f"{d}/{name}"] = f"{RES}/{d}/{name}"
        if getattr(DRIVES[d], "video", None) is not None:
            files[f"{d}/track.json"] = f"{RES}/{d}/track.json"
        if has_validation(DRIVES[d]):
            files[f"{d}/validation.json"] = f"{RES}/{d}/validation.json"
    return list(files.values())
