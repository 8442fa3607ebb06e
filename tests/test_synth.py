"""The synthetic-drive generator: truth physics, rendering accuracy, written files."""
from __future__ import annotations

from pathlib import Path

import av
import cv2
import numpy as np
import pandas as pd
import pytest

from pipeline.config import load_drive_metadata
from pipeline.synth.render import (Camera, MarkerSpec, RenderSpec, build_scene, leo_mesh,
                                   marker_centre_world, marker_circle_world, render_subframes)
from pipeline.synth.scenarios import scenario
from pipeline.synth.truth import CommandProfile, VehicleParams, simulate_truth
from pipeline.synth.write import (frame_times, generate_drive, log_times, resolve_scenario,
                                  shared_span_truth)

ROBOTS = {"leo_rover": {}}


# ----------------------------------------------------------------------------- truth physics
def test_no_torque_no_motion():
    idle = CommandProfile(t_s=(0.0, 3.0), left_mps=(0.0, 0.0), right_mps=(0.0, 0.0))
    sol = simulate_truth(VehicleParams(), idle, 3.0)
    y = sol.state(np.linspace(0, 3, 301))
    assert np.abs(y).max() == 0.0
    # a command, but (almost) no torque available: the robot does not move either
    weak = VehicleParams(torque_limit_Nm=1e-12)
    sol = simulate_truth(weak, CommandProfile.trapezoid(0.2, 0.5, 1.0, 0.5, 0.4), 2.5)
    y = sol.state(np.linspace(0, 2.5, 251))
    assert np.abs(y[:6]).max() < 1e-9


def test_equal_wheel_commands_drive_straight():
    sol = simulate_truth(VehicleParams(), CommandProfile.trapezoid(0.5, 1.0, 2.0, 1.0, 0.4), 5.0)
    y = sol.state(np.linspace(0, 5, 501))
    assert y[0, -1] > 1.0                     # it moved forward ...
    assert np.abs(y[1]).max() < 1e-9          # ... without drifting sideways
    assert np.abs(y[2]).max() < 1e-9          # ... or turning


def test_unequal_commands_turn_towards_the_slower_side():
    prof = CommandProfile.trapezoid(0.5, 1.0, 2.0, 1.0, 0.1, 0.4)   # left slower
    sol = simulate_truth(VehicleParams(), prof, 5.0)
    end = sol.state(5.0)
    assert end[2] > 0.05 and end[1] > 0.0    # yaw grows counter-clockwise (a left turn)


def test_slip_positive_accelerating_negative_braking():
    prof = CommandProfile.trapezoid(0.5, 1.0, 2.0, 1.0, 0.4)
    sol = simulate_truth(VehicleParams(), prof, 5.0)
    kappa_acc = sol.quantities(np.linspace(0.8, 1.4, 7))["kappa"]
    kappa_brake = sol.quantities(np.linspace(3.7, 4.3, 7))["kappa"]
    assert (kappa_acc > 1e-4).all()
    assert (kappa_brake < -1e-5).all()


def test_low_friction_spins_up_and_slides():
    sc = scenario("low_friction")
    sol = simulate_truth(sc.vehicle, sc.profile, sc.duration_s, sc.pose)
    k = sol.quantities(np.linspace(0, sc.duration_s, 2001))["kappa"]
    assert k.max() > 0.3 and k.min() < -0.3


def _preset_truth_figures(name: str) -> dict:
    """Truth figures (docs/formats.md, "Definitions") of a full-length preset over the span video and log share."""
    sc = scenario(name)
    sol = simulate_truth(sc.vehicle, sc.profile, sc.duration_s, sc.pose)
    t_frames = frame_times(sc)
    t_log = log_times(sc, np.random.default_rng(sc.seed))
    fig = shared_span_truth(sol, max(t_frames[0], t_log[0]), min(t_frames[-1], t_log[-1]),
                            sc.marker.body_xy_m, sc.vehicle.nominal_wheel_radius_m)
    fig["kappa"] = sol.quantities(fig["t"])["kappa"]
    fig["scenario"] = sc
    return fig


def test_paper_straight_reproduces_the_papers_figures():
    """Jaskot & Posiadala 2021: 6.58 % displacement difference, < 1 % velocity difference."""
    fig = _preset_truth_figures("paper_straight")
    sc = fig["scenario"]
    m0, m1 = sc.profile.motion_span_s
    assert m1 - m0 == pytest.approx(9.141, abs=1e-9)
    assert fig["displacement_difference_pct"] == pytest.approx(6.5, abs=0.5)
    assert 0.0 < fig["velocity_difference_pct"] < 1.0
    assert 0.38 < fig["v_track"].max() < 0.42
    # the loaded radius is only a little below nominal: the difference is slip, not geometry
    assert 0.0636 <= sc.vehicle.rolling_radius_m < sc.vehicle.nominal_wheel_radius_m
    t, k = fig["t"], fig["kappa"].mean(axis=0)
    start, brake = (t > m0 + 0.1) & (t < m0 + 1.0), (t > sc.profile.t_s[-2]) & (t < m1)
    assert k[start].min() > 0.1                       # the wheels spin up ahead of the body
    assert k[brake].min() < -0.05                     # the body runs ahead while braking
    gap = fig["s_cmd"] - fig["s_track"]
    assert gap[t < sc.profile.t_s[-2]].max() > gap[-1] > 0    # braking gives a little back


def test_time_scaled_drive_is_dynamically_similar():
    """Compressed in time, a drive keeps its speeds and slip percentages; distances scale."""
    full = _preset_truth_figures("paper_straight")
    sc = scenario("paper_straight")
    tiny = sc.scaled_to(3.0)
    f = 3.0 / sc.duration_s
    sol = simulate_truth(tiny.vehicle, tiny.profile, tiny.duration_s, tiny.pose)
    t_full = np.linspace(1.5, 10.0, 9)
    a, b = sol.state(t_full * f), simulate_truth(sc.vehicle, sc.profile, sc.duration_s, sc.pose).state(t_full)
    assert np.allclose(a[3], b[3], atol=1e-5)                 # same body speeds
    assert np.allclose(a[6:10], b[6:10], atol=1e-4)           # same wheel speeds
    assert np.allclose(a[0] - a[0, 0], f * (b[0] - b[0, 0]), atol=1e-5)
    t_frames = frame_times(tiny)
    t_log = log_times(tiny, np.random.default_rng(tiny.seed))
    fig = shared_span_truth(sol, max(t_frames[0], t_log[0]), min(t_frames[-1], t_log[-1]),
                            tiny.marker.body_xy_m, tiny.vehicle.nominal_wheel_radius_m)
    assert fig["displacement_difference_pct"] == pytest.approx(full["displacement_difference_pct"], abs=0.1)


def test_low_friction_spin_up_dominates():
    fig = _preset_truth_figures("low_friction")
    assert fig["displacement_difference_pct"] > 10.0


# ----------------------------------------------------------------------------- rendering
def test_clean_marker_centroid_within_0p05_px_of_projected_centre():
    W, H = 320, 240
    marker = MarkerSpec(disc_radius_m=0.03, ring_radius_m=0.045)
    cam = Camera.look_at((0.0, -3.2, 1.9), (0.0, 0.0, 0.1), width=W, height=H, hfov_deg=24)
    scene = build_scene(cam, RenderSpec(width=W, height=H, supersample=6, clean=True), leo_mesh(),
                        marker, None, plain_floor=True)
    red_minus_green = marker.color_bgr[2] - marker.color_bgr[1]
    vv, uu = np.mgrid[0:H, 0:W]
    for pose in [(0.0, 0.0, 0.0), (0.13, 0.07, 0.6), (-0.21, 0.05, 2.0)]:
        img, _ = render_subframes(scene, [pose], [np.zeros(4)])
        centre = cam.project(marker_centre_world(pose, marker)[None])[0][0]
        # coverage of the red disc: linear in R - G between the disc and the white ring
        cover = np.clip((img[..., 2] - img[..., 1]) / red_minus_green, 0, 1)
        mid = cam.project(marker_circle_world(pose, marker, 0.0375, n=200))[0]
        mask = np.zeros((H, W), np.uint8)
        cv2.fillPoly(mask, [np.round(mid).astype(np.int32)], 1)
        cover = cover * mask
        centroid = np.array([(cover * uu).sum(), (cover * vv).sum()]) / cover.sum()
        assert np.abs(centroid - centre).max() < 0.05
        # and the rasteriser is exact to 0.03 px against the projected disc's area centroid
        P = cam.project(marker_circle_world(pose, marker, marker.disc_radius_m, n=4000))[0]
        x, y = P[:, 0], P[:, 1]
        x1, y1 = np.roll(x, -1), np.roll(y, -1)
        cross = x * y1 - x1 * y
        area_c = np.array([((x + x1) * cross).sum(), ((y + y1) * cross).sum()]) / (3 * cross.sum())
        assert np.abs(centroid - area_c).max() < 0.03


# ----------------------------------------------------------------------------- written drives
@pytest.fixture(scope="module")
def tiny_drives(tmp_path_factory):
    raw = tmp_path_factory.mktemp("raw")
    out = {}
    for kind in ("csv_rad", "ros2", "csv_ticks"):
        out[kind] = generate_drive(raw, "paper_straight", width=160, height=120, duration_s=2.0,
                                   supersample=2, n_subframes=3, log_kind=kind,
                                   drive_id=f"tiny_{kind}")
    out["qvga"] = generate_drive(raw, "paper_straight", width=320, height=240, duration_s=2.0,
                                 supersample=3, drive_id="tiny_qvga")
    return raw, out


def test_written_drive_is_valid_and_complete(tiny_drives):
    raw, out = tiny_drives
    folder = raw / "tiny_csv_rad"
    meta = load_drive_metadata(folder / "drive.yaml", drive="tiny_csv_rad", robots=ROBOTS)
    assert len(meta["calibration"]["image_points"]) >= 4
    marker = pd.read_csv(folder / "truth" / "marker.csv")
    assert list(marker.columns[:6]) == ["frame", "t_video_s", "u_px", "v_px", "x_m", "y_m"]
    # a user's click: 0.5-1.1 px off the true centre (rounded to 0.1 px)
    off = np.hypot(*(np.asarray(meta["marker"]["center_px"]) - marker.loc[0, ["u_px", "v_px"]]))
    assert 0.43 <= off <= 1.17
    with av.open(str(folder / "video.mp4")) as c:
        frames = [(f.pts * f.time_base, f.to_ndarray(format="bgr24").shape) for f in c.decode(video=0)]
    assert len(frames) == len(marker)
    assert frames[0][1] == (120, 160, 3)
    assert np.allclose([float(t) for t, _ in frames], marker["t_video_s"], atol=1e-6)
    log = pd.read_csv(folder / "wheels.csv")
    assert (np.diff(log["t_s"]) > 0).all()
    assert {"FL_rad", "RR_rad", "FL_vel_rads", "FL_torque_Nm", "FL_cmd_rads"} <= set(log.columns)
    truth = pd.read_json(folder / "truth" / "truth.json", typ="series")
    # the log clock is offset from the video clock
    assert truth["offset_s"] > 100.0
    assert truth["offset_s"] - log["t_s"].iloc[0] > 0.01      # the video starts after the log
    assert 0.5 < truth["displacement_difference_pct"] < 15
    # a person's tape measure of the marker's place: to the mm, within 4 sd (5 mm) of the truth, not it
    tape = np.asarray(meta["marker"]["body_xy_m"])
    assert np.allclose(tape, np.round(tape, 3), atol=1e-12)
    assert np.all(np.abs(tape - truth["marker_body_xy_m"]) <= 0.02) and not np.allclose(tape, truth["marker_body_xy_m"])


def test_cli_creates_a_missing_out_folder(tmp_path):
    from pipeline.synth.__main__ import main

    out = tmp_path / "not" / "yet" / "raw"
    main(["--out", str(out), "--only", "low_friction", "--frames-dir", str(tmp_path / "frames"),
          "--width", "160", "--height", "120", "--duration-s", "1.2", "--supersample", "1"])
    assert {"video.mp4", "wheels.csv", "drive.yaml", "truth"} <= {p.name for p in (out / "low_friction").iterdir()}
    with av.open(str(out / "low_friction" / "video.mp4")) as c:
        assert c.streams.video[0].codec_context.width == 160
    assert (tmp_path / "frames" / "low_friction.png").stat().st_size > 0


def test_bag_reads_back_in_leo_wheel_order(tiny_drives):
    from rosbags.highlevel import AnyReader

    from pipeline.leo_msgs import WHEEL_STATES_ORDER, WHEEL_STATES_TOPIC, typestore_with_leo_msgs

    raw, _ = tiny_drives
    csv = pd.read_csv(raw / "tiny_csv_rad" / "wheels.csv")
    load_drive_metadata(raw / "tiny_ros2" / "drive.yaml", drive="tiny_ros2", robots=ROBOTS)
    rows = []
    with AnyReader([raw / "tiny_ros2" / "wheels"], default_typestore=typestore_with_leo_msgs(2)) as reader:
        conns = [c for c in reader.connections if c.topic == WHEEL_STATES_TOPIC]
        assert conns
        for conn, ts, data in reader.messages(connections=conns):
            msg = reader.deserialize(data, conn.msgtype)
            stamp = msg.stamp.sec + msg.stamp.nanosec * 1e-9
            rows.append([stamp, *msg.position])
    got = np.array(rows)
    assert 30 <= len(got) <= 50                     # ~20 Hz over 2 s
    # the same drive as the CSV one, but 20 Hz: compare with the CSV where the two logs meet,
    # and with the exact truth angles at the bag's stamps (float32 in the message)
    assert np.allclose(got[0, 1:], [csv[f"{w}_rad"].iloc[0] for w in WHEEL_STATES_ORDER], atol=1e-6)
    sc = resolve_scenario("paper_straight", width=160, height=120, duration_s=2.0, log_kind="ros2")
    sol = simulate_truth(sc.vehicle, sc.profile, sc.duration_s, sc.pose)
    theta = sol.state(got[:, 0] - sc.log.t0_log_s + sc.log.start_s)[10:14]
    truth_order = ("FL", "FR", "RL", "RR")
    for j, w in enumerate(WHEEL_STATES_ORDER):
        assert np.allclose(got[:, 1 + j], theta[truth_order.index(w)], atol=1e-5), w


def test_tick_counters_wrap_and_unwrap_to_the_angle(tiny_drives):
    raw, _ = tiny_drives
    meta = load_drive_metadata(raw / "tiny_csv_ticks" / "drive.yaml", drive="t", robots=ROBOTS)
    tpr, bits = meta["encoder"]["ticks_per_rev"], meta["encoder"]["counter_bits"]
    log = pd.read_csv(raw / "tiny_csv_ticks" / "wheels.csv")
    ref = pd.read_csv(raw / "tiny_csv_rad" / "wheels.csv")
    wrapped = 0
    for w in ("FL", "FR", "RL", "RR"):
        c = log[f"{w}_ticks"].to_numpy()
        assert c.min() >= 0 and c.max() < 2 ** bits
        d = np.diff(c)
        wrapped += int((d < -(2 ** (bits - 1))).sum())
        d = (d + 2 ** (bits - 1)) % 2 ** bits - 2 ** (bits - 1)
        angle = np.concatenate([[0], np.cumsum(d)]) * 2 * np.pi / tpr
        expect = np.interp(log["t_s"] - log["t_s"].iloc[0] + ref["t_s"].iloc[0], ref["t_s"], ref[f"{w}_rad"])
        assert np.allclose(angle, expect - expect[0], atol=4 * 2 * np.pi / tpr + 0.02)
    assert wrapped >= 1


def test_decoded_video_shows_the_marker_where_truth_says(tiny_drives):
    """Through blur, noise, flicker and H.264: a plain red-centroid finds the truth centre."""
    raw, _ = tiny_drives
    folder = raw / "tiny_qvga"
    marker = pd.read_csv(folder / "truth" / "marker.csv")
    found = []
    with av.open(str(folder / "video.mp4")) as c:
        for k, frame in enumerate(c.decode(video=0)):
            img = frame.to_ndarray(format="bgr24").astype(np.float32)
            u, v = marker.loc[k, ["u_px", "v_px"]]
            u0, v0, r = int(round(u)), int(round(v)), 5
            win = img[v0 - r:v0 + r + 1, u0 - r:u0 + r + 1]
            w = np.clip(win[..., 2] - win[..., 1] - 40, 0, None)
            vv, uu = np.mgrid[v0 - r:v0 + r + 1, u0 - r:u0 + r + 1]
            found.append([(w * uu).sum() / w.sum(), (w * vv).sum() / w.sum()])
    found = np.array(found)
    truth = marker[["u_px", "v_px"]].to_numpy()
    errors = np.hypot(*(found - truth).T)
    print(f"red-centroid vs truth: rms {np.sqrt(np.mean(errors ** 2)):.3f} px, max {errors.max():.3f} px")
    assert np.sqrt(np.mean(errors ** 2)) < 0.35
    # the truth belongs to its own frame: one frame off is clearly worse
    late = np.hypot(*(found[1:] - truth[:-1]).T)
    assert np.sqrt(np.mean(late ** 2)) > 1.5 * np.sqrt(np.mean(errors ** 2))


def test_one_seed_gives_the_same_bytes(tmp_path):
    """A drive generated twice from one seed is byte-identical, file by file (video.mp4 too).

    x264's macroblock tree read uninitialised memory: the same frames encoded twice in one
    process gave other bytes (decoded frames 12-53 grey levels apart) whenever the heap differed,
    so the second of two generations always differed from the first. The allocations between the
    two generations stand for whatever else a process does (a test session, a study)."""
    def files(folder):
        return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}

    kw = dict(width=160, height=120, duration_s=1.5, supersample=1, drive_id="d")
    first = files(Path(generate_drive(tmp_path / "a", "lab_pivot", **kw)["folder"]))
    heap = [bytearray(np.random.default_rng(k).bytes(4096 + 97 * k)) for k in range(500)]
    second = files(Path(generate_drive(tmp_path / "b", "lab_pivot", **kw)["folder"]))
    del heap
    assert set(first) == set(second) and "video.mp4" in first
    assert [name for name in first if first[name] != second[name]] == []


def test_the_example_drives_carry_the_generators_tape_measures():
    """raw/<id>/drive.yaml marker.body_xy_m is what the generator writes for the scenario (its own
    random stream: the rest of a drive does not change with it), never the exact truth, and a tape's
    errors spread as its 5 mm sd says (12 drives: RMS within 2x of it)."""
    import yaml

    from pipeline.synth.scenarios import SCENARIOS
    from pipeline.synth.write import scenario_tape_measure
    from tests.conftest import REPO

    errors = []
    for name, make in SCENARIOS.items():
        sc = make()
        meta = yaml.safe_load((REPO / "raw" / name / "drive.yaml").read_text())
        want = scenario_tape_measure(sc)
        assert meta["marker"]["body_xy_m"] == want, name
        assert want != [round(v, 3) for v in sc.marker.body_xy_m], name
        errors += list(np.subtract(want, sc.marker.body_xy_m))
    assert 0.0025 < float(np.sqrt(np.mean(np.square(errors)))) < 0.01
