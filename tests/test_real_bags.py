"""The real polimi_omni ROS 1 bags (../shared/real/polimi_omni, skipped where absent) as drives:
a drive folder is just ``wheels.bag`` (a symlink to the bag, in a temp dir) and a drive.yaml
naming the robot, the pose topic, the wheel topic with its joints and the encoder ticks; the
whole workflow runs through snakemake on both bags.

The bounds are about twice the measured figures (they go in the closing note), each with its
reason: they fail if the reading of the bag, the sync or the kinematics go wrong.
"""
from __future__ import annotations

import json
import subprocess

import pandas as pd
import pytest
import yaml

from tests.conftest import REPO, SHARED_REAL, snakemake_env

SNAKEMAKE = str(REPO / ".venv" / "bin" / "snakemake")
BAGS = SHARED_REAL / "polimi_omni"
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not (BAGS / "bag1.bag").is_file(),
                                 reason="../shared/real/polimi_omni is not present")]

DRIVE_YAML = {
    "robot": "polimi_omni",
    "motion": {"topic": "/robot/pose"},
    "wheels": {"topic": "/wheel_states",
               "joints": {"FL": "front_left", "FR": "front_right", "RL": "rear_left",
                          "RR": "rear_right"},
               "position": "ticks"},
    "encoder": {"ticks_per_rev": 210},
}


def make_real_drives(raw):
    for n in (1, 2):
        folder = raw / f"polimi_bag{n}"
        folder.mkdir(parents=True)
        (folder / "wheels.bag").symlink_to(BAGS / f"bag{n}.bag")
        meta = dict(DRIVE_YAML, description=f"polimi_omni bag{n}.bag")
        (folder / "drive.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    return raw


@pytest.fixture(scope="module")
def real_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("real")
    raw, results = make_real_drives(tmp / "raw"), tmp / "results"
    proc = subprocess.run([SNAKEMAKE, "--cores", "2", "--config", f"raw_dir={raw}",
                           f"results_dir={results}"], cwd=REPO, capture_output=True, text=True,
                          env=snakemake_env(), timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return raw, results


@pytest.fixture(scope="module")
def real_results(real_run):
    return real_run[1]


def _json(results, drive, name):
    return json.loads((results / drive / name).read_text())


def test_outputs_of_a_motion_capture_mecanum_drive(real_results):
    for d in ("polimi_bag1", "polimi_bag2"):
        folder = real_results / d
        for name in ("measured.csv", "trajectory.csv", "commanded.csv", "sync.json", "slip.json",
                     "fit.json", "kinematic.json", "report.html", "recording.rrd"):
            assert (folder / name).is_file(), (d, name)
        # no video, no track; the skid-steer model says it does not apply, and makes no numbers
        assert not (folder / "track.csv").exists()
        assert not (folder / "simulation.csv").exists()
        fit = _json(real_results, d, "fit.json")
        assert fit["applies"] is False and "mecanum" in fit["reason"]
        traj = pd.read_csv(folder / "trajectory.csv")
        assert {"yaw_rad", "omega_rads"} <= set(traj.columns)
        cmd = pd.read_csv(folder / "commanded.csv")
        assert {"vx_cmd_mps", "vy_cmd_mps", "omega_cmd_rads"} <= set(cmd.columns)
        html = (folder / "report.html").read_text()
        assert "does not apply" in html
        # the paper model's figures: a sentence saying why, no placeholder image
        assert '<span id="fig10_torque">' in html and html.count("Not drawn:") == 1
        assert '<figure id="fig10_torque"' not in html


def test_dropouts_stay_gaps(real_results):
    """bag2's bridge repeats the last pose for up to 1.2 s at a time (7764 of 17448 messages
    held): none of those repeats is a measured sample."""
    m = pd.read_csv(real_results / "polimi_bag2" / "measured.csv")
    assert len(m) < 17448 - 7000
    assert m["t_source_s"].diff().max() > 1.0


def test_sideways_motion_is_commanded(real_results):
    """bag1 drives sideways too: the mecanum kinematics give it a sideways velocity."""
    cmd = pd.read_csv(real_results / "polimi_bag1" / "commanded.csv")
    assert cmd["vy_cmd_mps"].abs().max() > 0.2     # measured 0.4-0.5 m/s sideways legs


def test_effective_radius_agrees_between_bags(real_results):
    """Both bags see the same wheels: the effective radii agree within a few standard errors
    (measured 0.0755 and 0.0753 m, stderr ~0.0003 m)."""
    k1 = _json(real_results, "polimi_bag1", "kinematic.json")
    k2 = _json(real_results, "polimi_bag2", "kinematic.json")
    r1, r2 = k1["effective_radius_m"], k2["effective_radius_m"]
    se = (k1["effective_radius_m_stderr"] ** 2 + k2["effective_radius_m_stderr"] ** 2) ** 0.5
    assert abs(r1 - r2) < 4 * se + 0.001
    assert 0.072 < r1 < 0.079          # nominal 0.07 "could be a bit off": 7-8 % measured
    assert k1["effective_lever_m"] is None       # bag1 never turns: l + w is not identified
    assert 0.30 < k2["effective_lever_m"] < 0.42   # nominal 0.369, measured 0.359
    # calibrated odometry of bag2 (rotations and forward legs): measured 12.3 % -> 1.6 %
    assert k2["odometry_fitted"]["final_position_error_pct"] < 0.5 * \
        k2["odometry_nominal"]["final_position_error_pct"]


def test_pose_and_wheel_clocks(real_results):
    """One robot clock: the two bags' offsets, each from the forward twist component (the
    motion both bags share), agree within a few ms (measured -9.4 +- 22.7 ms and -4.9 +- 14.4
    ms, 4.5 ms apart); the uncertainty holds the spread of the twist components, which lag
    differently (bag1 sideways -27.2 ms, bag2 yaw rate +9.5 ms)."""
    s1 = _json(real_results, "polimi_bag1", "sync.json")
    s2 = _json(real_results, "polimi_bag2", "sync.json")
    for s in (s1, s2):
        assert s["method"] == "twist-forward"
        assert abs(s["offset_s"]) < 0.02               # measured 9.4 and 4.9 ms
        methods = {c["method"] for c in s["candidates"]}
        assert {"xcorr", "slip-fit", "start-of-motion", "velocity-vector", "twist-vx"} <= methods
        twist = [c["offset_s"] for c in s["candidates"] if c["method"].startswith("twist-")]
        assert s["uncertainty_s"] >= max(twist) - min(twist) - 1e-9    # the spread counts
    assert abs(s1["offset_s"] - s2["offset_s"]) < 0.01   # measured 4.5 ms apart
    assert s1["uncertainty_s"] < 0.05 and s2["uncertainty_s"] < 0.03   # measured 22.7, 14.4 ms


def test_readme_real_drives_block_is_generated_from_this_run(real_run):
    """README's real_drives block is what pipeline.docs renders from this run's results: the
    real figures are generated, never typed (regenerate with
    ``python -m pipeline.docs --results-dir <examples> --real-results-dir <this run's results>
    --real-raw-dir <its drive folders> README.md``)."""
    from pipeline import docs
    from pipeline.config import read_yaml, validate_config

    raw, results = real_run
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    src = docs.Sources(results, raw, validate_config(read_yaml(REPO / "config" / "config.yaml")))
    rendered = docs.render(readme, None, file="README.md", real=src, only=())
    block = docs.BLOCK.search(rendered[rendered.index("<!-- generated: real_drives -->"):])
    assert "polimi_bag1" in block.group("body") and "polimi_bag2" in block.group("body")
    assert rendered == readme, ("README.md's real_drives block differs from this run: "
                                "regenerate it (see this test's docstring)")


def test_stamps_bursty_poses_and_wandering_publishers():
    """Why re-timing the poses on their sequence would not help: the pose stamps come in bursts
    (measured 4.8 % and 3.1 % of the intervals below a quarter of the median), the wheel stamps
    never do, yet both wander against their sequence numbers by tens of ms (measured pose 16 and
    23 ms, wheels 23 and 43 ms): the publishers do not run at a fixed rate."""
    from pipeline.motion.capture import pose_topic_stamps, stamp_regularity

    for n in (1, 2):
        bag = BAGS / f"bag{n}.bag"
        pose = stamp_regularity(*pose_topic_stamps(bag, "/robot/pose"))
        wheels = stamp_regularity(*pose_topic_stamps(bag, "/wheel_states"))
        assert pose["burst_fraction"] > 0.015 and wheels["burst_fraction"] < 0.001
        assert 160 < pose["rate_hz"] < 180 and 45 < wheels["rate_hz"] < 52
        assert wheels["envelope_wander_ms"] > 10 and pose["envelope_wander_ms"] > 8


def test_bag2_starts_with_a_turn_on_the_spot(real_results):
    """bag2's first motion is a turn on the spot: the wheels' mean travel stays at tick noise
    while they turn, so the start of motion on the mean travel matched a later start, 2.56 s
    off. With the heading and all four wheels it sees the turn (measured +58 ms, 63 ms from
    the offset, within its 32 ms error and fit-window spread of 2)."""
    sync = _json(real_results, "polimi_bag2", "sync.json")
    onset = next(c for c in sync["candidates"] if c["method"] == "start-of-motion")
    assert abs(onset["offset_s"] - sync["offset_s"]) < 0.15         # measured 0.063 s
    cmd = pd.read_csv(real_results / "polimi_bag2" / "commanded.csv")
    moving = (cmd[["FL_m", "FR_m", "RL_m", "RR_m"]] - cmd[["FL_m", "FR_m", "RL_m", "RR_m"]].iloc[0]
              ).abs().max(axis=1) > 0.02
    first = cmd.loc[moving.idxmax()]
    assert first["FL_m"] - cmd["FL_m"].iloc[0] > 0 > first["FR_m"] - cmd["FR_m"].iloc[0]  # left fwd, right back
    assert abs(first["s_cmd_m"] - cmd["s_cmd_m"].iloc[0]) < 0.01
