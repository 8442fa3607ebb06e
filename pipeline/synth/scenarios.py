"""The example drives: scenario descriptions (truth parameters, camera, log) and presets."""
from __future__ import annotations

from dataclasses import dataclass, field, replace

from pipeline.synth.render import MarkerSpec, OccluderSpec, RenderSpec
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
    calib_click_noise_px: float = 0.2   # a user's clicking error on the calibration points
    seed: int = 1

    def scaled_to(self, duration_s: float) -> "Scenario":
        """The same drive compressed/stretched in time to ``duration_s`` of simulation."""
        f = duration_s / self.duration_s
        return replace(self, profile=self.profile.scaled(f), duration_s=duration_s,
                       video_start_s=self.video_start_s * f, video_end_s=self.video_end_s * f,
                       occlude_at_s=None if self.occlude_at_s is None else self.occlude_at_s * f,
                       log=replace(self.log, start_s=self.log.start_s * f,
                                   end_margin_s=self.log.end_margin_s * f))


PAPER_RUN_S = 9.141


def _paper_straight() -> Scenario:
    # Table 1: weight 61 N, nominal r_k 0.064 m, mu 0.7, torque 0.133 N m, run time 9.141 s.
    veh = VehicleParams(mu=0.7, rolling_radius_m=0.0602, torque_limit_Nm=0.133)
    t0 = 1.0
    prof = CommandProfile.trapezoid(t0, 1.2, PAPER_RUN_S - 2.4, 1.2, 0.42)
    return Scenario(drive_id="paper_straight",
                    description="synthetic: the paper's straight run (Table 1 parameters, peak ~0.4 m/s, "
                                "9.141 s of commanded motion) on a laminate floor",
                    vehicle=veh, profile=prof, duration_s=t0 + PAPER_RUN_S + 1.6,
                    video_start_s=0.43, video_end_s=t0 + PAPER_RUN_S + 1.45,
                    pose=InitialPose(0.15, 0.0, 0.0),
                    log=LogSpec(kind="csv_rad", rate_hz=50.0), seed=11)


def _skid_turn() -> Scenario:
    veh = VehicleParams(mu=0.7, rolling_radius_m=0.0615, torque_limit_Nm=0.4)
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
                    seed=12)


def _low_friction() -> Scenario:
    # a slippery floor (Pacejka "snow"-like curve): spin-up when starting, sliding when braking
    veh = VehicleParams(mu=0.2, pacejka_B=5.0, pacejka_C=2.0, pacejka_E=1.0,
                        rolling_radius_m=0.0625, rolling_resistance=0.02, torque_limit_Nm=0.5,
                        kp_Nms=0.25, ki_Nm=2.0)
    t0 = 0.9
    prof = CommandProfile.trapezoid(t0, 0.15, 4.5, 0.12, 0.5)
    return Scenario(drive_id="low_friction",
                    description="synthetic: low friction (mu 0.2), abrupt start and stop: wheel spin-up "
                                "and sliding; wrapping 16-bit encoder counters",
                    vehicle=veh, profile=prof, duration_s=8.2, video_start_s=0.35, video_end_s=8.1,
                    pose=InitialPose(0.0, 0.0, 0.0),
                    camera=CameraSpec(position_m=(1.9, -2.7, 1.8), target_m=(1.85, 0.3, 0.0)),
                    log=LogSpec(kind="csv_ticks", rate_hz=100.0, jitter_s=0.0008, t0_log_s=52.125,
                                start_s=0.1),
                    seed=13)


def _occluded_distorted() -> Scenario:
    veh = VehicleParams(mu=0.6, rolling_radius_m=0.0612, torque_limit_Nm=0.4)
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
                    seed=14)


SCENARIOS = {f().drive_id: f for f in (_paper_straight, _skid_turn, _low_friction, _occluded_distorted)}


def scenario(name: str) -> Scenario:
    """A preset scenario by drive id."""
    try:
        return SCENARIOS[name]()
    except KeyError:
        raise KeyError(f"unknown scenario '{name}' (known: {', '.join(SCENARIOS)})") from None
