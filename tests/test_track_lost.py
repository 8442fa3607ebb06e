"""The lost-target tests of the tracker (pipeline.tracking.lost, .motion, .step): a frame is found
only if the match passes more than its score.

* the synthetic hard case (pipeline.synth.hard_case: a turning robot moving 46-58 px/frame,
  motion blur, a hand covering the marker) through the image-sequence reader: the issue's
  "Must show" (no found frame > 3 px from the truth, >= 80 % of the visible frames found), also
  with the score thresholds lowered so far that the score alone cannot protect;
* hand-made frames for each test: a static look-alike on the background (background), a
  look-alike where the target was last found (stopped), two look-alikes without motion
  (ambiguous);
* the motion model: constant turn rate, dead reckoning through a gap.
"""
from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np
import pandas as pd
import pytest
import yaml

from pipeline.synth.hard_case import write_hard_case
from pipeline.tracking import Marker, TrackingParams, plane_of, track_frames, track_video
from pipeline.tracking.motion import MotionModel
from pipeline.tracking.params import LOST_REASONS


@pytest.fixture(scope="module")
def hard(tmp_path_factory):
    folder = tmp_path_factory.mktemp("hard")
    info = write_hard_case(folder)
    meta = yaml.safe_load((folder / "drive.yaml").read_text())
    return folder, info["truth"], meta


def _track_hard(hard, params=TrackingParams(), plane=True):
    folder, truth, meta = hard
    H = plane_of(meta, None, None) if plane else None
    track = track_video(folder / "video", Marker.from_meta(meta), params,
                        fps_override=meta["video"]["fps"], plane_homography=H)
    j = track.merge(truth, on="frame", suffixes=("", "_t"))
    err = np.hypot(j["u_px"] - j["u_px_t"], j["v_px"] - j["v_px_t"]).to_numpy()
    found = ~j["lost"].to_numpy()
    visible = j["visible_fraction"].to_numpy() >= 0.999   # as validation.json counts visible
    return track, err, found, visible


@pytest.mark.parametrize("plane", [True, False], ids=["plane", "image"])
def test_hard_case_must_show(hard, plane):
    track, err, found, visible = _track_hard(hard, plane=plane)
    print(f"hard case ({'plane' if plane else 'image'}): found {found.sum()}/{len(found)}, "
          f"visible found {(found & visible).sum()}/{visible.sum()}, max error of found "
          f"{err[found].max():.2f} px, lost reasons {track.attrs['lost_reason_counts']}")
    assert not (found & (err > 3.0)).any()                       # the bound
    assert (found & visible).sum() >= 0.8 * visible.sum()         # the 80 %
    # measured: 0.15 px (plane: the round mark's centre, 17 of 21 visible frames found),
    # 0.41 px (image: the click, 21 of 21); about twice that as the bound
    assert err[found].max() <= (0.3 if plane else 0.8)
    assert not (found & ~visible).any() or err[found & ~visible].max() <= 3.0
    assert set(track.attrs["lost_reason_counts"]) <= set(LOST_REASONS)


def test_hard_case_without_trusting_the_score(hard):
    # Score thresholds so low that every frame's best match passes them: the hand-covered
    # frames must still not be reported as found elsewhere (the appearance test and the motion
    # gate reject them). Measured: frame 10 (marker fully covered) lost by "appearance", the
    # partly covered frames found within 1.22 px.
    low = replace(TrackingParams(), lost_score=0.1, reacquire_score=0.1, template_update_low=0.1,
                  far_match_score=0.1)
    track, err, found, visible = _track_hard(hard, low)
    print(f"hard case, score thresholds 0.1: lost {track.attrs['lost_reasons']}, max error "
          f"{err[found].max():.2f} px")
    assert not (found & (err > 3.0)).any()
    assert not found[10]                                         # visible_fraction 0 there
    assert track.attrs["lost_reasons"][10] in ("appearance", "motion_gate", "background")


# ------------------------------------------------------------------------- hand-made scenes

W, H, R = 200, 120, 6.0


def _floor(seed=0):
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.uniform(60, 140, (H, W)).astype(np.float32), (0, 0), 1.5)
    return img


def _disc(img, u, v, r=R):
    """A dark disc in a white ring, anti-aliased (4x supersampled), drawn into ``img``."""
    s = 4
    m_ring = np.zeros((H * s, W * s), np.uint8)
    m_disc = np.zeros_like(m_ring)
    c = (int(round((u + 0.5) * s - 0.5)), int(round((v + 0.5) * s - 0.5)))
    cv2.circle(m_ring, c, int(1.5 * r * s), 255, -1)
    cv2.circle(m_disc, c, int(r * s), 255, -1)
    ring = cv2.resize(m_ring.astype(np.float32) / 255, (W, H), interpolation=cv2.INTER_AREA)
    disc = cv2.resize(m_disc.astype(np.float32) / 255, (W, H), interpolation=cv2.INTER_AREA)
    img[:] = img * (1 - ring) + 245 * ring
    img[:] = img * (1 - disc) + 30 * disc
    return img


def _frames(positions, extra=(), seed=0):
    """Frames with the target at ``positions`` (None: hidden) and look-alikes ``extra``: one
    list of static positions for every frame, or a list per frame."""
    out = []
    for k, p in enumerate(positions):
        img = _floor(seed)
        here = extra[k] if extra and isinstance(extra[0], list) else extra
        for q in here:
            _disc(img, *q)
        if p is not None:
            _disc(img, *p)
        img += np.random.default_rng(100 + k).normal(0, 1.5, img.shape).astype(np.float32)
        bgr = cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
        out.append((k, k / 30.0, bgr))
    return out


def test_static_look_alike_is_background():
    # The target moves 14 px/frame to the right, then disappears (leaves through a trapdoor);
    # a static identical disc waits exactly where the motion predicts it next. The score and
    # the gate cannot tell; the background test can: that disc was already there before.
    pos = [(20.0 + 14 * k, 60.0) for k in range(5)] + [None] * 3
    decal = (20.0 + 14 * 5, 60.0)
    track = track_frames(_frames(pos, extra=[decal]), Marker(0, *pos[0], R), TrackingParams())
    assert not track["lost"][:5].any()
    assert track["lost"][5:].all()
    assert set(track.attrs["lost_reasons"][k] for k in (5, 6, 7)) <= {"background", "stopped"}
    assert track.attrs["lost_reasons"][5] == "background"


def test_left_behind_on_a_look_alike_is_stopped():
    # The target moves 14 px/frame, then is hidden from frame 4 on, and a look-alike lies where
    # it was last found (what a tracker left behind sees: the target's last place still looks
    # like it). The match there did not move although the target was moving: stopped.
    pos = [(20.0 + 14 * k, 60.0) for k in range(4)] + [None] * 3
    extra = [[] for _ in range(4)] + [[pos[3]] for _ in range(3)]
    track = track_frames(_frames(pos, extra=extra), Marker(0, *pos[0], R), TrackingParams())
    assert not track["lost"][:4].any()
    assert track["lost"][4:].all()
    assert track.attrs["lost_reasons"][4] == "stopped"
    assert track.attrs["lost_reason_counts"]["stopped"] >= 2


def test_redetection_keeps_a_far_look_alike_out():
    # The target moves 2 px/frame, is hidden for 8 frames (longer than motion_memory_frames)
    # and comes back where it was going; from its loss on a slightly smaller disc (score 0.84)
    # lies 100 px away. The whole-frame re-detection must not hand it the track (it once did
    # when the motion was forgotten, and then lost the real target for good): beyond the
    # still-growing motion gate a match needs far_match_score.
    pos = [(40.0 + 2 * k, 60.0) for k in range(5)] + [None] * 8 + [
        (40.0 + 2 * k, 60.0) for k in range(13, 18)]
    extra = [[] for _ in range(5)] + [[(150.0, 60.0, 5.5)] for _ in range(13)]
    track = track_frames(iter(_frames(pos, extra=extra)), Marker(0, *pos[0], R), TrackingParams())
    lost = track["lost"].to_numpy()
    assert lost[5:13].all() and not lost[:5].any() and not lost[13:].any()
    assert np.abs(track["u_px"][13:] - [p[0] for p in pos[13:]]).max() < 0.5
    assert "motion_gate" in set(track.attrs["lost_reasons"].values())


def test_look_alikes_without_motion_are_ambiguous():
    # Two identical discs 30 px apart, marked on the left one; in the next frame both moved
    # 15 px to the left: the left one is 15 px from the key position, the right one too. No
    # motion is known yet to tell them apart: the frame is lost as ambiguous, not guessed.
    first = [(60.0, 60.0), (90.0, 60.0)]
    moved = [(45.0, 60.0), (75.0, 60.0)]
    frames = _frames([None, None], extra=[first, moved], seed=1)
    track = track_frames(iter(frames), Marker(0, *first[0], R), TrackingParams())
    assert bool(track["lost"][1])
    assert track.attrs["lost_reasons"][1] == "ambiguous"
    # one disc alone moving the same: found
    frames = _frames([first[0], moved[0]], seed=1)
    track = track_frames(iter(frames), Marker(0, *first[0], R), TrackingParams())
    assert not track["lost"].any()
    assert abs(track["u_px"][1] - moved[0][0]) < 0.5


def test_motion_model_turns_and_bridges_gaps():
    p = TrackingParams()
    # a circle of radius 100 px, 0.3 rad per frame: 30 px/frame
    pts = [(100 * math.cos(0.3 * k), 100 * math.sin(0.3 * k)) for k in range(8)]
    m = MotionModel(0, *pts[0], 5.0)
    for k in (1, 2):
        m.found(k, *pts[k], p)
    u, v = m.position_at(3, p)
    assert math.hypot(u - pts[3][0], v - pts[3][1]) < 0.5       # constant turn: exact
    cv_u, cv_v = 2 * np.array(pts[2]) - np.array(pts[1])
    assert math.hypot(cv_u - pts[3][0], cv_v - pts[3][1]) > 8   # constant velocity: not
    m.lost(3)
    m.lost(4)
    u, v, radius = m.predict(5, p)                                # dead reckoning, 2 missed
    assert math.hypot(u - pts[5][0], v - pts[5][1]) < 1.0
    assert radius >= p.reacquire_radius_px and math.isfinite(radius)
    m.found(5, *pts[5], p)                                        # velocity kept, not the chord
    u, v = m.position_at(6, p)
    assert math.hypot(u - pts[6][0], v - pts[6][1]) < 1.0
    for k in range(7, 7 + p.motion_memory_frames + 1):
        m.lost(k)
    assert not m.knows_motion(7 + p.motion_memory_frames, p)
    assert m.predict(7 + p.motion_memory_frames, p)[2] == math.inf   # whole-frame re-detection
    # ... still bounded by the motion gate, which keeps growing (a bounded speed since the
    # loss): a look-alike elsewhere must score far_match_score (the occluded e2e drive)
    late = 7 + p.motion_memory_frames
    assert m.gate_px(late - 1, p) < m.gate_px(late, p) < m.gate_px(late + 10, p) < math.inf
    assert MotionModel(0, 10.0, 10.0, 5.0).gate_px(3, p) == math.inf   # no motion ever measured


def test_track_stage_counts_lost_reasons_in_its_checks(tmp_path):
    # The background scene as a drive's image-sequence video, through the stage's CLI: every
    # lost frame is counted by reason in track.json, and the rejections are a named check.
    import json

    from pipeline.track import main as track_main

    pos = [(20.0 + 14 * k, 60.0) for k in range(5)] + [None] * 3
    video = tmp_path / "video"
    video.mkdir()
    for k, _, bgr in _frames(pos, extra=[(20.0 + 14 * 5, 60.0)]):
        cv2.imwrite(str(video / f"img_{k:03d}.png"), bgr)
    meta = {"robot": "leo_rover", "video": {"fps": 30.0},
            "calibration": {"image_points": [[0, 0], [100, 0]], "world_points": [[0, 0], [1, 0]]},
            "marker": {"frame": 0, "center_px": list(pos[0]), "radius_px": R}}
    (tmp_path / "drive.yaml").write_text(yaml.safe_dump(meta))
    out = tmp_path / "track.json"
    track_main(["--drive", "d1", "--params", json.dumps({"tracking": {}}),
                "--meta", str(tmp_path / "drive.yaml"), "--video", str(video),
                "--out-track", str(tmp_path / "track.csv"),
                "--out-tracker-text", str(tmp_path / "track.txt"), "--out-track-json", str(out)])
    summary = json.loads(out.read_text())
    assert summary["lost_frames"] == 3
    assert sum(summary["lost_reasons"].values()) == 3 and summary["lost_reasons"]["background"] >= 1
    check = next(c for c in summary["checks"] if c["name"] == "marker_rejected")
    assert check["severity"] == "warning" and check["figures"]["rejected_frames"] == 3
    assert "3 of 8 frames lost" in check["message"]


def test_lost_reason_checks_severity():
    from pipeline.track_checks import lost_reason_checks

    assert lost_reason_checks({}, 100) == ({"lost_reasons": {}}, [])
    _, found = lost_reason_checks({"low_score": 4}, 100)
    assert [c.severity for c in found] == ["info"]          # the score's own verdict only
    _, found = lost_reason_checks({"low_score": 4, "ambiguous": 1}, 100)
    assert [c.severity for c in found] == ["warning"] and found[0].figures["rejected_frames"] == 1
