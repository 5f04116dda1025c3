"""
Settings of the simulated vehicle (SimConfig) and the limits its airframe flies by.

The limits are the scenario's `risouav_planner.scenario.UavLimits`, the same class the planner
plans with, so that `risouav_sim --scenario` flies the limits the plan assumed. Pure Python.
"""

from dataclasses import dataclass, field
import math

from risouav_planner.scenario import UavLimits

AIRFRAMES = ('heading', 'multicopter')
_LIMIT_NAMES = ('v_max', 'u_max', 'w_max', 'v_dot_max', 'u_dot_max', 'w_dot_max')


def sim_limits(v_max=8.0, u_max=3.0, w_max=1.5, v_dot_max=3.0, u_dot_max=2.0, w_dot_max=3.0):
    """
    Speed limits of eq. (1) and acceleration limits of eq. (14) as a UavLimits.

    m/s, rad/s, m/s^2, rad/s^2. The airframe has no altitude band nor clearance of its own
    (those bind the planner), so z_min/z_max are unbounded and the clearance is 0. Raises
    ValueError naming a limit that is not > 0.
    """
    given = (v_max, u_max, w_max, v_dot_max, u_dot_max, w_dot_max)
    values = dict(zip(_LIMIT_NAMES, map(float, given)))
    for name, value in values.items():
        if not value > 0:
            raise ValueError(f'limit {name} must be > 0, got {value}')
    return UavLimits(**values, z_min=-math.inf, z_max=math.inf, clearance=0.0)


@dataclass(frozen=True)
class SimConfig:
    """
    What the simulated vehicle is and where it starts (SI units, ENU, PX4 parameter names).

    limits: the airframe's eq. (1)/(14) limits; start (3,) and start_yaw: the pose on the
    ground; home: (lat deg, lon deg, alt m) of the local origin, alt the WGS84 ellipsoidal
    height (the sim's AMSL: geoid separation 0), a scenario's origin if it has one; loss_timeout:
    COM_OF_LOSS_T, s; failsafe: COM_OBL_RC_ACT, 'hold' or 'land'; wind (3,) mean, m/s, gust
    std, m/s; gps_noise: reported-position noise std, m; seed: of the one noise generator;
    rate: physics Hz (>= 100); speed_factor: sim time per wall time; takeoff_altitude:
    MIS_TAKEOFF_ALT, m; rtl_altitude: RTL_RETURN_ALT, m; battery_wh: capacity, Wh;
    airframe: 'heading' (eq. (1), sim.airframe.Dynamics) or 'multicopter' (holonomic,
    sim.airframe.MulticopterDynamics); jerk_max: MPC_JERK_MAX, m/s^3 (multicopter);
    resume_offboard: PX4's return to OFFBOARD when the offboard signal comes back during its
    loss failsafe (off: the failsafe mode stays, as the bridge's tests still expect).
    """

    limits: UavLimits = field(default_factory=sim_limits)
    start: tuple = (0.0, 0.0, 0.0)
    start_yaw: float = 0.0
    home: tuple = (47.397742, 8.545594, 488.0)
    loss_timeout: float = 1.0
    failsafe: str = 'hold'
    wind: tuple = (0.0, 0.0, 0.0)
    gust: float = 0.0
    gps_noise: float = 0.0
    seed: int = 0
    rate: float = 100.0
    speed_factor: float = 1.0
    takeoff_altitude: float = 2.5
    rtl_altitude: float = 30.0
    battery_wh: float = 100.0
    system_id: int = 1
    airframe: str = 'heading'
    jerk_max: float = 8.0
    resume_offboard: bool = False

    def __post_init__(self):
        """Refuse settings the sim cannot run with (ValueError says which)."""
        if self.failsafe not in ('hold', 'land', 'return'):
            raise ValueError(f"failsafe must be 'hold', 'land' or 'return', got "
                             f"{self.failsafe!r}")
        if self.airframe not in AIRFRAMES:
            raise ValueError(f"airframe must be one of {', '.join(AIRFRAMES)}, got "
                             f"{self.airframe!r}")
        if not self.jerk_max > 0:
            raise ValueError(f'jerk_max must be > 0, got {self.jerk_max}')
        if not self.rate >= 100.0:
            raise ValueError(f'physics rate must be >= 100 Hz, got {self.rate}')
        if not self.speed_factor > 0:
            raise ValueError(f'speed factor must be > 0, got {self.speed_factor}')
