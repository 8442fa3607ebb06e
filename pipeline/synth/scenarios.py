"""The example drives: scenario descriptions (truth parameters, camera, log) and presets."""
from __future__ import annotations

from dataclasses import dataclass, field, replace

from pipeline.synth.render import FloorTagsSpec, MarkerSpec, OccluderSpec, RenderSpec
from pipeline.synth.truth import CommandProfile, InitialPose, VehicleParams


@dataclass(frozen=True)
class CameraSpec:
    """Where the camera stands and how it sees (metres, degrees, OpenCV distortion)."""

    position_m: tuple[float, float, float] = (1.8, -2.6, 1.7)
    target_m: tuple[float, float, float] = (1.75, 0.35, 0.0)
    hfov_deg: float = 68.0
    dist_coeffs: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0)
    give_intrinsics: bool = False      # write camera_matrix / dist_coeffs into drive.yaml


@dataclass(frozen=True)
class LogSpec:
    """The wheel log: format, rate and clock.

    ``kind``: ``csv_rad`` (cumulative angles), ``csv_ticks`` (wrapping encoder counters) or
    ``ros2`` (a ROS 2 bag folder ``wheels/`` of ``leo_msgs/msg/WheelStates``).
    """

    kind: str = "csv_rad"
    rate_hz: float = 50.0
    jitter_s: float = 0.0015
    t0_log_s: float = 1000.37          # log clock at simulation time ``start_s``
    start_s: float = 0.0               # simulation time of the first sample
    end_margin_s: float = 0.0          # the log stops this long before the simulation ends
    ticks_per_rev: int = 16384
    counter_bits: int = 16
    counter_start: tuple[int, int, int, int] = (61000, 12, 40000, 65000)
    vel_noise_rads: float = 0.02


@dataclass(frozen=True)
class MocapSpec:
    """A motion-capture stream beside the video (``motion.csv``), from the truth.

    A rigid body on the robot's geometric centre, sampled at ``rate_hz`` on its own clock
    (``t0_motion_s`` at simulation time ``start_s``), Gaussian noise ``noise_m`` per axis and
    ``yaw_noise_rad``; the tracked point is the marker (``motion.point_m``). A dropout (the body
    occluded) of ``dropout_s`` starts ``dropout_at`` of the way through the motion: rows with
    empty positions, as a capture system's export has them.
    """

    rate_hz: float = 120.0
    noise_m: float = 0.0003
    yaw_noise_rad: float = 0.002
    t0_motion_s: float = 512.0431       # motion clock at simulation time ``start_s``
    start_s: float = 0.0
    dropout_at: float = 0.55            # fraction of the motion span
    dropout_s: float = 0.25


@dataclass(frozen=True)
class Scenario:
    """One synthetic drive: truth, filming and logging."""

    drive_id: str
    description: str
    vehicle: VehicleParams
    profile: CommandProfile
    duration_s: float                   # simulated time
    video_start_s: float                # simulation time of frame 0's mid-exposure
    video_end_s: float                  # last frame's mid-exposure at or before this time
    pose: InitialPose = InitialPose()
    camera: CameraSpec = CameraSpec()
    render: RenderSpec = RenderSpec()
    marker: MarkerSpec = MarkerSpec()
    occluder: OccluderSpec | None = None
    occlude_at_s: float | None = None   # place the occluder so that it hides the marker then
    occluder_depth_frac: float = 0.35   # ... this far from the marker towards the camera
    log: LogSpec = LogSpec()
    floor_tags: FloorTagsSpec | None = None   # ArUco tags on the floor: calibration.aruco
    # A user's click (marker.center_px, every calibration point) lands this far off the true
    # point (px, uniform in the range), in a random direction.
    click_error_px: tuple[float, float] = (0.5, 1.1)
    seed: int = 1
    surface: str = "default"            # drive.yaml `surface:`; its floor parameters are FLOORS[surface]
    mocap: MocapSpec | None = None      # also write motion.csv (motion capture, the reference)
    # drive.yaml marker.body_xy_m: the marker's place on the body as a person reads it off a tape
    # measure, the truth plus a Gaussian error of this sd per axis (their own random stream), rounded to
    # the millimetre; None: not given
    tape_error_m: float | None = 0.005

    def scaled_to(self, duration_s: float) -> "Scenario":
        """The same drive compressed/stretched in time to ``duration_s`` of simulation.

        A dynamically similar drive: times scale by ``f = duration_s / self.duration_s`` at the
        same speeds, so every acceleration scales by ``1/f`` and with it every force and torque
        (friction and rolling-resistance coefficients, torque limit, damping, PI gains: ``kp/f``,
        ``ki/f^2``, anti-windup time ``f``), the mass and inertias unchanged. Slips, slip ratios and
        the percentages (docs/formats.md, "Definitions") are those of the full drive; distances scale by ``f``.
        """
        f = duration_s / self.duration_s
        v = self.vehicle
        vehicle = replace(v, mu=v.mu / f, rolling_resistance=v.rolling_resistance / f,
                          torque_limit_Nm=v.torque_limit_Nm / f,
                          bearing_damping_Nms=v.bearing_damping_Nms / f,
                          kp_Nms=v.kp_Nms / f, ki_Nm=v.ki_Nm / f ** 2, antiwindup_s=v.antiwindup_s * f)
        return replace(self, vehicle=vehicle, profile=self.profile.scaled(f), duration_s=duration_s,
                       video_start_s=self.video_start_s * f, video_end_s=self.video_end_s * f,
                       occlude_at_s=None if self.occlude_at_s is None else self.occlude_at_s * f,
                       log=replace(self.log, start_s=self.log.start_s * f,
                                   end_margin_s=self.log.end_margin_s * f),
                       mocap=None if self.mocap is None else replace(
                           self.mocap, start_s=self.mocap.start_s * f,
                           dropout_s=self.mocap.dropout_s * f))


PAPER_RUN_S = 9.141

# ---------------------------------------------------------------------------------------------
# The synthetic world: one set of floor (and tyre-on-floor) truth parameters per surface, shared by
# every drive on it. The motor settings (torque limit, PI gains) are the robot's firmware and may
# differ from drive to drive; the wheel-driven models do not depend on them.
# ---------------------------------------------------------------------------------------------

#: surface -> floor/tyre parameters of :class:`VehicleParams` (peak friction, Pacejka shape, loaded
#: rolling radius, rolling resistance)
FLOORS: dict[str, dict] = {
    # a dry lab floor: grippy rubber (mu 0.7, default Pacejka B 10, C 1.9, E 0.97), 0.0615 m loaded radius
    "lab_floor": dict(mu=0.7, pacejka_B=10.0, pacejka_C=1.9, pacejka_E=0.97, rolling_radius_m=0.0615,
                      rolling_resistance=0.03),
    # the paper's floor: slippery and hard (peak mu 0.054, stiff tread B 60), radius 0.3 % below nominal
    "slippery_floor": dict(mu=0.054, pacejka_B=60.0, pacejka_C=1.9, pacejka_E=0.97, rolling_radius_m=0.0638,
                           rolling_resistance=0.008),
    # wet ice: very low friction with a soft "snow" curve
    "wet_ice": dict(mu=0.045, pacejka_B=5.0, pacejka_C=2.0, pacejka_E=1.0, rolling_radius_m=0.0625,
                    rolling_resistance=0.01),
}


def on_floor(surface: str, **motor) -> VehicleParams:
    """The robot on ``surface`` (its :data:`FLOORS` parameters) with the given motor settings."""
    return VehicleParams(**FLOORS[surface], **motor)


def ramps(*segments: tuple[float, float, float]) -> CommandProfile:
    """A command from rest: each ``(duration_s, left_mps, right_mps)`` ramps linearly to its speeds."""
    t, left, right = [0.0], [0.0], [0.0]
    for d, a, b in segments:
        t.append(t[-1] + d)
        left.append(a)
        right.append(b)
    return CommandProfile(tuple(t), tuple(left), tuple(right))


#: the short example drives: small frames, 30 fps
SHORT_RENDER = RenderSpec(width=320, height=240)
#: motor torque limit of the short drives: turning on the spot on the grippy lab floor needs ~0.5 N m
SHORT_TORQUE_LIMIT_NM = 0.8


def _paper_straight() -> Scenario:
    # Table 1: weight 61 N, nominal r_k 0.064 m, torque 0.133 N m, run time 9.141 s; the paper's
    # 6.58 % displacement difference with < 1 % velocity difference (docs/synth.md, "paper_straight").
    # * loaded rolling radius only 0.3 % below nominal: the cruise speeds agree to < 1 %;
    # * the rest is start-up slip: an abrupt speed command (0.1 s ramp) drives the PI controller
    #   into its 0.133 N m limit, the wheels break loose and reach the commanded speed in ~0.25 s
    #   while the body needs ~1.3 s. By kinematics, ~0.2 m of spin-up at 0.4 m/s needs a mean body
    #   acceleration of only ~0.3 m/s^2 while the wheels spin, i.e. a traction coefficient of a
    #   few hundredths: a slippery floor (peak mu 0.054, falling to ~0.035 when spinning); with the
    #   0.133 N m limit a wheel can break loose at all only if mu < 0.133 / (0.0638 * 15.25) = 0.14;
    # * a stiff tread (B 60, slip stiffness B C mu = 6.2 per unit slip) on a hard floor (rolling
    #   resistance 0.008): small slip while cruising;
    # * a brisk 0.64 s ramp-down, just beyond what the grip allows at its end: the body runs
    #   ~2 cm ahead of the wheels while braking (paper Fig. 8).
    veh = on_floor("slippery_floor", torque_limit_Nm=0.133)
    t0, ramp_up_s, ramp_down_s = 1.0, 0.1, 0.64
    prof = CommandProfile.trapezoid(t0, ramp_up_s, PAPER_RUN_S - ramp_up_s - ramp_down_s, ramp_down_s,
                                    0.395)
    return Scenario(drive_id="paper_straight",
                    description="synthetic: the paper's straight run (Table 1 torque limit, peak ~0.4 m/s, "
                                "9.141 s of commanded motion): abrupt start with wheel spin-up on a "
                                "slippery floor, body ahead while braking",
                    vehicle=veh, profile=prof, duration_s=t0 + PAPER_RUN_S + 1.6,
                    video_start_s=0.43, video_end_s=t0 + PAPER_RUN_S + 1.45,
                    pose=InitialPose(0.15, 0.0, 0.0),
                    log=LogSpec(kind="csv_rad", rate_hz=50.0), seed=11, surface="slippery_floor")


def _skid_turn() -> Scenario:
    veh = on_floor("lab_floor", torque_limit_Nm=0.4)
    prof = CommandProfile(t_s=(0.0, 0.8, 1.6, 2.6, 3.2, 5.6, 6.2, 7.0, 7.8),
                          left_mps=(0, 0, 0.3, 0.3, 0.10, 0.10, 0.3, 0.3, 0),
                          right_mps=(0, 0, 0.3, 0.3, 0.42, 0.42, 0.3, 0.3, 0))
    cam = CameraSpec(position_m=(1.3, -2.2, 2.0), target_m=(1.3, 0.7, 0.0), hfov_deg=72.0)
    return Scenario(drive_id="skid_turn",
                    description="synthetic: skid-steer left turn (left side 0.10 m/s, right 0.42 m/s), "
                                "wheel log as a ROS 2 bag",
                    vehicle=veh, profile=prof, duration_s=9.4, video_start_s=0.27, video_end_s=9.25,
                    pose=InitialPose(0.0, -0.3, 0.0), camera=cam,
                    log=LogSpec(kind="ros2", rate_hz=20.0, jitter_s=0.003, t0_log_s=1712.0, start_s=0.0),
                    seed=12, surface="lab_floor")


def _low_friction() -> Scenario:
    # wet-ice-like floor (mu 0.045, soft Pacejka "snow" curve) and a strong motor (0.5 N m):
    # an abrupt launch to 0.5 m/s spins the wheels for ~1.5 s (the body gains only ~0.33 m/s^2);
    # a gentler 0.8 s ramp-down still lets the body slide ahead at the end, but the spin-up
    # clearly dominates (strong slip, > 10 % displacement difference)
    veh = on_floor("wet_ice", torque_limit_Nm=0.5, kp_Nms=0.25, ki_Nm=2.0)
    t0, ramp_up_s, ramp_down_s = 0.9, 0.1, 0.8
    prof = CommandProfile.trapezoid(t0, ramp_up_s, 6.9 - t0 - ramp_up_s - ramp_down_s, ramp_down_s, 0.5)
    return Scenario(drive_id="low_friction",
                    description="synthetic: very low friction (mu 0.045), abrupt start: strong wheel "
                                "spin-up, then sliding at the stop; wrapping 16-bit encoder counters",
                    vehicle=veh, profile=prof, duration_s=8.2, video_start_s=0.35, video_end_s=8.1,
                    pose=InitialPose(0.0, 0.0, 0.0),
                    camera=CameraSpec(position_m=(1.9, -2.7, 1.8), target_m=(1.85, 0.3, 0.0)),
                    log=LogSpec(kind="csv_ticks", rate_hz=100.0, jitter_s=0.0008, t0_log_s=52.125,
                                start_s=0.1),
                    seed=13, surface="wet_ice")


def _occluded_distorted() -> Scenario:
    veh = on_floor("lab_floor", torque_limit_Nm=0.4)
    prof = CommandProfile.trapezoid(1.0, 1.0, 6.0, 1.0, 0.33)
    cam = CameraSpec(position_m=(0.6, -2.3, 1.5), target_m=(1.5, 0.6, 0.0), hfov_deg=88.0,
                     dist_coeffs=(-0.28, 0.09, 0.0, 0.0, 0.0), give_intrinsics=True)
    return Scenario(drive_id="occluded_distorted",
                    description="synthetic: straight diagonal run behind a pole that hides the marker; "
                                "wide-angle lens with barrel distortion",
                    vehicle=veh, profile=prof, duration_s=10.8, video_start_s=0.6, video_end_s=10.6,
                    pose=InitialPose(-0.2, -0.1, 0.25), camera=cam,
                    occluder=OccluderSpec(xy_m=(0.0, 0.0), size_m=(0.08, 0.08), height_m=3.0),
                    occlude_at_s=5.2,
                    log=LogSpec(kind="csv_rad", rate_hz=40.0, t0_log_s=3600.5, start_s=0.0,
                                end_margin_s=0.5),
                    seed=14, surface="lab_floor")


# ---------------------------------------------------------------------------------------------
# Drives with ArUco tags: one on the robot (centre and heading, no click) and four on the floor at
# known centres (the calibration, no clicked points). One lab set-up: the same floor tags and camera.
TAG_FLOOR = FloorTagsSpec(dictionary="DICT_4X4_50", size_m=0.15,
                          tags=((3, -0.15, -0.45, 0.06), (4, 1.25, -0.45, -0.11),
                                (5, 1.25, 0.85, 0.17), (6, -0.15, 0.85, -0.04)))
TAG_CAMERA = CameraSpec(position_m=(0.55, -1.55, 1.45), target_m=(0.55, 0.25, 0.0), hfov_deg=62.0)
TAG_RENDER = RenderSpec(width=480, height=360)
# on the robot: a 0.14 m tag of DICT_4X4_50, printed a quarter turn from the robot's forward axis
TAG_MARKER = MarkerSpec(body_xy_m=(-0.03, 0.0), aruco=("DICT_4X4_50", 7, 0.14), tag_yaw_rad=1.5707963267948966)


def _tags_straight() -> Scenario:
    veh = on_floor("lab_floor", torque_limit_Nm=0.4)
    prof = CommandProfile.trapezoid(0.6, 0.5, 2.2, 0.5, 0.3)
    return Scenario(drive_id="tags_straight",
                    description="synthetic: straight run with an ArUco tag on the robot and four on the floor "
                                "(calibration from the floor tags, no clicks)",
                    vehicle=veh, profile=prof, duration_s=4.6, video_start_s=0.3, video_end_s=4.45,
                    pose=InitialPose(0.0, 0.1, 0.0), camera=TAG_CAMERA, render=TAG_RENDER,
                    marker=TAG_MARKER, floor_tags=TAG_FLOOR,
                    log=LogSpec(kind="csv_rad", rate_hz=50.0, t0_log_s=200.25), seed=21, surface="lab_floor")


def _tags_turn() -> Scenario:
    # turning with the inner side backing a little needs more torque than driving straight
    veh = on_floor("lab_floor", torque_limit_Nm=0.8)
    prof = CommandProfile(t_s=(0.0, 0.5, 1.0, 1.5, 1.9, 4.3, 4.7, 5.2),
                          left_mps=(0, 0, 0.2, 0.2, -0.05, -0.05, 0.2, 0),
                          right_mps=(0, 0, 0.2, 0.2, 0.3, 0.3, 0.2, 0))
    return Scenario(drive_id="tags_turn",
                    description="synthetic: left turn (about 75 degrees) with an ArUco tag on the robot "
                                "(heading measured) and four on the floor",
                    vehicle=veh, profile=prof, duration_s=5.8, video_start_s=0.3, video_end_s=5.65,
                    pose=InitialPose(0.05, -0.15, 0.0), camera=TAG_CAMERA, render=TAG_RENDER,
                    marker=TAG_MARKER, floor_tags=TAG_FLOOR,
                    log=LogSpec(kind="csv_rad", rate_hz=50.0, t0_log_s=310.5), seed=22, surface="lab_floor")


def _short(drive_id: str, surface: str, description: str, profile: CommandProfile, duration_s: float,
           camera: CameraSpec, seed: int, log: LogSpec = LogSpec(), pose: InitialPose = InitialPose()) -> Scenario:
    """A short example drive (a few seconds, 320x240): video from 0.2 s to 0.15 s before the end."""
    return Scenario(drive_id=drive_id, description=description,
                    vehicle=on_floor(surface, torque_limit_Nm=SHORT_TORQUE_LIMIT_NM), profile=profile,
                    duration_s=duration_s, video_start_s=0.2, video_end_s=duration_s - 0.15, pose=pose,
                    camera=camera, render=SHORT_RENDER, log=log, seed=seed, surface=surface)


#: a camera filming a ~1 m x 0.6 m patch ahead of the start from the side
_NEAR = CameraSpec(position_m=(0.45, -1.7, 1.35), target_m=(0.45, 0.15, 0.0), hfov_deg=62.0)


def _lab_arc() -> Scenario:
    return _short("lab_arc", "lab_floor", "synthetic: lab floor, left arc (left side 0.12 m/s, right 0.36 m/s)",
                  ramps((0.4, 0, 0), (0.5, 0.12, 0.36), (2.6, 0.12, 0.36), (0.5, 0, 0)), 4.6,
                  _NEAR, seed=21, log=LogSpec(kind="csv_rad", rate_hz=50.0, t0_log_s=210.5))


def _lab_pivot() -> Scenario:
    return _short("lab_pivot", "lab_floor",
                  "synthetic: lab floor, forward, pivot turn on the spot (sides -0.25/+0.25 m/s), forward",
                  ramps((0.4, 0, 0), (0.3, 0.25, 0.25), (0.7, 0.25, 0.25), (0.3, 0, 0), (0.3, -0.25, 0.25),
                        (1.4, -0.25, 0.25), (0.3, 0, 0), (0.3, 0.25, 0.25), (0.7, 0.25, 0.25), (0.3, 0, 0)),
                  5.6, _NEAR, seed=22,
                  log=LogSpec(kind="ros2", rate_hz=20.0, jitter_s=0.003, t0_log_s=3305.0))


def _lab_s_curve() -> Scenario:
    return _short("lab_s_curve", "lab_floor", "synthetic: lab floor, S-curve (right bend, then left bend)",
                  ramps((0.4, 0, 0), (0.5, 0.36, 0.14), (1.1, 0.36, 0.14), (0.6, 0.14, 0.36), (1.1, 0.14, 0.36),
                        (0.5, 0, 0)), 4.7, _NEAR, seed=23,
                  log=LogSpec(kind="csv_ticks", rate_hz=100.0, jitter_s=0.0008, t0_log_s=77.25, start_s=0.1))


def _lab_tight_turn() -> Scenario:
    # the regime of tags_turn's turn (inner side backing slowly), which no other lab drive covers:
    # forward, a tight left turn (left -0.06, right +0.32 m/s), the mirrored right turn, stop
    return _short("lab_tight_turn", "lab_floor",
                  "synthetic: lab floor, forward, tight left turn then tight right turn, the inner side "
                  "backing slowly (-0.06 / +0.32 m/s)",
                  ramps((0.4, 0, 0), (0.3, 0.25, 0.25), (0.4, 0.25, 0.25), (0.3, -0.06, 0.32), (1.0, -0.06, 0.32),
                        (0.4, 0.32, -0.06), (1.0, 0.32, -0.06), (0.3, 0, 0)), 4.6, _NEAR, seed=26,
                  log=LogSpec(kind="csv_ticks", rate_hz=100.0, jitter_s=0.0008, t0_log_s=45.5, start_s=0.1))


def _slippery_arc() -> Scenario:
    return _short("slippery_arc", "slippery_floor",
                  "synthetic: slippery floor (the paper's), gentle left arc (0.16 / 0.30 m/s)",
                  ramps((0.4, 0, 0), (1.0, 0.16, 0.30), (2.4, 0.16, 0.30), (1.0, 0, 0)), 5.2, _NEAR, seed=24,
                  log=LogSpec(kind="csv_rad", rate_hz=50.0, t0_log_s=12.0))


def _slippery_s_curve() -> Scenario:
    return _short("slippery_s_curve", "slippery_floor",
                  "synthetic: slippery floor (the paper's), S-curve with gentle ramps",
                  ramps((0.4, 0, 0), (1.0, 0.29, 0.15), (0.9, 0.29, 0.15), (0.8, 0.15, 0.29), (0.9, 0.15, 0.29),
                        (1.0, 0, 0)), 5.4, _NEAR, seed=25,
                  log=LogSpec(kind="csv_rad", rate_hz=50.0, t0_log_s=640.0))


SCENARIOS = {f().drive_id: f for f in (_paper_straight, _skid_turn, _low_friction, _occluded_distorted,
                                       _tags_straight, _tags_turn, _lab_arc, _lab_pivot, _lab_s_curve,
                                       _lab_tight_turn, _slippery_arc, _slippery_s_curve)}


def scenario(name: str) -> Scenario:
    """A preset scenario by drive id."""
    try:
        return SCENARIOS[name]()
    except KeyError:
        raise KeyError(f"unknown scenario '{name}' (known: {', '.join(SCENARIOS)})") from None
