"""The real robot's world: the scenario sections that make the simulation the thesis's ATMOS
(section 6.2: PX4 with an EKF fed by motion capture, a ZED Mini stereo camera, a Jetson Orin NX,
pneumatic on/off thrusters driven by PWM, an air-bearing floor that is never level, a station
built to tolerances). ``diagrams/ideal.yaml`` turns every effect off.

A field written as a range ``[lo, hi]`` is drawn uniformly per episode in campaigns and taken at
its midpoint by ``drake-dock dock`` (:func:`drake_dock.sim.world.draw_world`); a range with
lo == hi is a fixed value. Units are in the field names.
"""

from dataclasses import dataclass, field


def _range(lo: float, hi: float | None = None):
    return field(default_factory=lambda: [lo, lo if hi is None else hi])


@dataclass
class OdometryConfig:
    """What the autonomy knows of the robot's state: an EKF fed by motion capture (PX4)."""

    # Samples per second of the odometry (PX4's vehicle_odometry stream) [Hz].
    rate_hz: float = 50.0
    # Delay from measurement to delivery to the autonomy [s].
    latency_s: float = 0.0
    # White noise on each sample: position [m], yaw [deg], velocity [m/s], yaw rate [deg/s].
    position_sigma_m: float = 0.0
    yaw_sigma_deg: float = 0.0
    velocity_sigma_m_s: float = 0.0
    yaw_rate_sigma_deg_s: float = 0.0
    # Probability that a sample is lost [-].
    dropout: float = 0.0


@dataclass
class CalibrationError:
    """How the true camera differs from the nominal one that perception and IBVS use (the
    renderer draws with the true one)."""

    # Scale of the true focal lengths fx, fy [-] (range).
    focal_scale: list[float] = _range(1.0)
    # Offset of the true principal point along u and v [px] (range; sign drawn).
    principal_point_px: list[float] = _range(0.0)
    # Offset of the true camera mount from eq. (3.1), in the base frame, each axis [m] (range).
    mount_position_m: list[float] = _range(0.0)
    # Yaw of the true mount about the base's z [deg] (range; sign drawn).
    mount_yaw_deg: list[float] = _range(0.0)


@dataclass
class ComputeConfig:
    """Computation takes simulated time: an output appears after its stage's runtime, estimated
    from counted work (branch-and-bound nodes, ICP iterations, QP iterations) times calibrated
    costs, or fixed; never from the wall clock."""

    # Runtime multiplier of the onboard computer (Jetson Orin NX) against the calibration
    # machine [-]; 0 = computation takes no simulated time.
    onboard_slowdown: float = 0.0
    # A fixed runtime for every stage instead of the counted-work estimate [ms]; 0 = estimate.
    fixed_ms: float = 0.0


@dataclass
class ActuationConfig:
    """The thrusters: continuous (the controller's u applied as is) or on/off valves under PWM."""

    # continuous or pwm.
    thrusters: str = "continuous"
    # PWM period of the valve drivers [s].
    pwm_period_s: float = 0.1
    # Shortest valve opening [s]: shorter pulses are not fired (rounded to zero).
    min_pulse_s: float = 0.0
    # Delay from a pulse's command to the valve's thrust [s].
    valve_delay_s: float = 0.0
    # Per-thruster force scale: 1 + N(0, sigma^2), drawn per episode [-].
    force_scale_sigma: float = 0.0


@dataclass
class MismatchConfig:
    """How the plant differs from the controller's model (3.13) (ranges)."""

    # Plant mass and yaw inertia over the model's [-].
    mass_scale: list[float] = _range(1.0)
    inertia_scale: list[float] = _range(1.0)
    # Offset of the centre of mass from the geometric centre, in a drawn direction [m].
    com_offset_m: list[float] = _range(0.0)
    # Thrust of every thruster over the model's F_max [-].
    thrust_scale: list[float] = _range(1.0)


@dataclass
class DisturbanceConfig:
    """Forces the controller does not model."""

    # Tilt of the air-bearing floor, in a drawn direction: a constant force m g sin(tilt) [deg].
    floor_tilt_deg: list[float] = _range(0.0)
    # Viscous drag of the air bearings: F = -c v [N s/m].
    drag_n_s_m: float = 0.0


@dataclass
class StationBuildError:
    """How the built station differs from its CAD model (in the rendered station only; the model
    cloud, s_star and the contact stay nominal)."""

    # Offset of each frame part, each axis [m] (range; sign drawn per part and axis).
    part_offset_m: list[float] = _range(0.0)
    # Offset of each fiducial on the panel, in y and z [m] (range; sign drawn).
    fiducial_offset_m: list[float] = _range(0.0)


@dataclass
class RecoveryConfig:
    """Retries after a recoverable abort."""

    # DOCK attempts in all (the first one included).
    max_attempts: int = 3
    # Odometry lost for good while moving (ABORT stale_data): one open-loop brake on the momentum
    # dead-reckoned from the last fresh sample and the robot's own commands, at most this long
    # [s], then zero thrust (control/blind_brake.py); 0 = zero thrust at once (the robot coasts).
    blind_brake_max_s: float = 2.0
    # The mission's time [s] from the first odometry sample: past it the supervisor brakes and
    # ends at rest, ABORT(mission_timeout), rather than run on to the episode's end while moving.
    # None: the scenario's max_duration_s less the supervisor's brake_timeout_s (the brake ends
    # before the episode does; none when that is not positive).
    mission_budget_s: float | None = None
