"""Environment configuration: frozen nested dataclasses with units and validated ranges.

Every field documents its unit. ``EnvConfig.from_dict`` accepts a nested dict (as produced by
``to_dict``) and/or the flat names of the paper's swept parameters (``FLAT_KEYS``); unknown keys
raise ``ValueError`` naming the key. Derived quantities are properties, never stored fields.
Variants are made with ``EnvConfig.replace(**flat_or_nested)``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "WorldConfig",
    "RobotConfig",
    "HumanConfig",
    "SensorConfig",
    "BeliefConfig",
    "NavConfig",
    "CommConfig",
    "RewardConfig",
    "EnvConfig",
    "FLAT_KEYS",
    "WORLDS",
    "EVAL_SEED_BASE",
]

#: The seed space of scenarios (``env.reset(seed)``): training uses seeds 0 ...
#: EVAL_SEED_BASE - 1, evaluation (every benchmark, gate and study) EVAL_SEED_BASE and above,
#: so a learned policy is never evaluated on a scenario it was trained on. The one copy.
EVAL_SEED_BASE = 1_000_000


def _check(name: str, value: Any, ok: bool, allowed: str) -> None:
    """ValueError naming the field, the value and what is allowed; a value of the wrong type
    (a string where a number is wanted, ...) is reported as such, not as out of range."""
    if not ok:
        wants_number = "string" not in allowed and "'" not in allowed
        is_number = isinstance(value, int | float) and not isinstance(value, bool)
        if wants_number and not is_number:
            raise ValueError(f"config field {name!r} = {value!r} has the wrong type "
                             f"({type(value).__name__}); allowed: {allowed}")
        raise ValueError(f"config field {name!r} = {value!r} is out of range; allowed: {allowed}")


def _finite(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


@dataclass(frozen=True)
class WorldConfig:
    width: float = 30.0  # [m] warehouse interior width (x)
    height: float = 20.0  # [m] warehouse interior height (y)
    aisle_width: float = 2.4  # [m] free width between shelf rows
    shelf_depth: float = 1.0  # [m] depth of one shelf row
    cross_aisle_width: float = 2.0  # [m] width of the cross-aisles cutting the shelf rows
    n_cross_aisles: int = 2  # cross-aisles cutting every shelf column
    margin: float = 2.5  # [m] free perimeter corridor between outer wall and shelves
    n_walls: int = 4  # interior walls closing aisle mouths (the paper's wall count w)
    wall_thickness: float = 0.2  # [m]
    grid_resolution: float = 0.25  # [m] occupancy-grid cell size (planning, reachability)
    ascii_map: str | None = None  # optional ASCII layout ('x' shelf, '#' wall, '.' floor)
    ascii_cell: float = 1.0  # [m] size of one ASCII map character
    dt: float = 0.01  # [s] physics step (the paper's Δt)

    def validate(self) -> None:
        for name in ("width", "height", "aisle_width", "shelf_depth", "cross_aisle_width",
                     "margin", "wall_thickness", "grid_resolution", "ascii_cell"):
            v = getattr(self, name)
            _check(f"world.{name}", v, _finite(v) and v > 0, "a finite number > 0")
        _check("world.dt", self.dt, _finite(self.dt) and 0 < self.dt <= 0.05, "0 < dt <= 0.05 s")
        _check("n_walls", self.n_walls, isinstance(self.n_walls, int) and 0 <= self.n_walls <= 50,
               "an integer in [0, 50]")
        _check("world.n_cross_aisles", self.n_cross_aisles,
               isinstance(self.n_cross_aisles, int) and 0 <= self.n_cross_aisles <= 10,
               "an integer in [0, 10]")
        _check("world.ascii_map", self.ascii_map, self.ascii_map is None
               or isinstance(self.ascii_map, str), "None or a string")


@dataclass(frozen=True)
class RobotConfig:
    n_robots: int = 12  # number of robots (agents) (v0: 8)
    radius: float = 0.3  # [m]
    v_max: float = 1.5  # [m/s] cruise speed
    omega_max: float = 2.5  # [rad/s]
    accel_max: float = 1.0  # [m/s^2]
    decel_max: float = 1.0  # [m/s^2] braking used by avoidance
    goal_tolerance: float = 0.4  # [m]
    recovery_s: float = 5.0  # [s] stop after a collision (v0: 3)
    emergency_decel: float = 2.0  # [m/s^2] braking of a protective (hard) stop
    protective_stop_s: float = 2.0  # [s] a hard stop holds the robot this long (safety reset)
    min_goal_distance: float = 15.0  # [m] straight-line start-goal distance at least
    control_hz: float = 10.0  # [Hz] navigation/control rate
    lookahead: float = 0.8  # [m] pure-pursuit lookahead distance along the path
    heading_gain: float = 3.0  # [1/s] turn rate per radian of heading error
    turn_in_place: float = 1.0  # [rad] heading error above which the robot turns on the spot
    stop_speed: float = 0.05  # [m/s] slower counts as stopped (corner stop; a yield cap below)
    collision_speed: float = 0.1  # [m/s] a contact while faster than this is a collision
    goal_approach_speed: float = 0.1  # [m/s] speed floor of the final braking to the goal
    protective_field: float = 0.2  # [m] protective field ahead at standstill (+ v²/(2·a_emerg.))
    protective_field_width: float = 0.1  # [m] its half-width beyond the two radii
    protective_min_speed: float = 0.3  # [m/s] only a robot faster than this makes a hard stop
    start_clearance: float = 0.1  # [m] beyond the radius: starts, goals and first paths
    start_separation: float = 1.5  # [m] starts (and goals) at least this far apart

    def validate(self) -> None:
        _check("n_robots", self.n_robots, isinstance(self.n_robots, int) and self.n_robots >= 1,
               "an integer >= 1")
        for name in ("radius", "v_max", "omega_max", "accel_max", "decel_max", "goal_tolerance",
                     "control_hz", "lookahead", "heading_gain", "turn_in_place"):
            v = getattr(self, name)
            _check(f"robots.{name}", v, _finite(v) and v > 0, "a finite number > 0")
        _check("robots.emergency_decel", self.emergency_decel, _finite(self.emergency_decel)
               and self.emergency_decel >= self.decel_max, "a finite number >= decel_max")
        for name in ("recovery_s", "min_goal_distance", "protective_stop_s", "stop_speed",
                     "collision_speed", "goal_approach_speed", "protective_field",
                     "protective_field_width", "protective_min_speed", "start_clearance",
                     "start_separation"):
            v = getattr(self, name)
            _check(f"robots.{name}", v, _finite(v) and v >= 0, "a finite number >= 0")


@dataclass(frozen=True)
class HumanConfig:
    n_humans: int = 18  # number of human workers (v0: 12)
    radius: float = 0.25  # [m] (paper)
    pref_speed: float = 1.5  # [m/s] (paper)
    max_speed: float = 2.0  # [m/s] (paper)
    max_accel: float = 5.0  # [m/s^2] (paper)
    max_omega_deg: float = 360.0  # [deg/s] (paper)
    dwell_min_s: float = 2.0  # [s] dwell (picking) at a station, uniform in [min, max]
    dwell_max_s: float = 8.0  # [s]
    n_stations: int = 16  # pick stations along aisles
    picking_radius: float = 0.6  # [m] footprint of a picking worker with its cart (blocks aisles)
    # how humans react to robots (ORCA, the robots passive — robots never rely on it):
    # "none" ignores robots; "seen" avoids the robots in line of sight within the sensing range
    # (symmetric: exactly the robots that see the human); "all" avoids every robot. The paper
    # (Sec. V-F) runs ORCA among all agents, i.e. its humans do react; see README for the choice.
    avoid_robots: str = "none"
    crowd_hz: float = 10.0  # [Hz] crowd (FSM + ORCA) update rate
    goal_radius: float = 0.5  # [m] a worker this close to its station starts dwelling
    waypoint_radius: float = 0.6  # [m] ... to its next roadmap waypoint advances to the next
    walk_timeout_s: float = 90.0  # [s] FSM time transition: walking this long picks a new goal
    stall_timeout_s: float = 4.0  # [s] no progress while walking this long -> re-route
    pref_noise: float = 0.02  # [m/s] noise on the preferred velocity (breaks symmetric jams)
    orca_time_horizon: float = 2.0  # [s] ORCA horizon against other agents
    orca_obstacle_time_horizon: float = 0.5  # [s] ORCA horizon against shelves and walls
    orca_neighbor_dist: float = 5.0  # [m] ORCA considers agents within this distance
    start_clearance: float = 0.1  # [m] beyond the radius: free space a worker starts in
    start_separation: float = 1.0  # [m] workers start at least this far apart (and from robots)
    route_clearance: float = 0.05  # [m] beyond the radius: stations must be reachable so

    def validate(self) -> None:
        _check("n_humans", self.n_humans, isinstance(self.n_humans, int) and self.n_humans >= 0,
               "an integer >= 0")
        for name in ("radius", "pref_speed", "max_speed", "max_accel", "max_omega_deg", "crowd_hz",
                     "picking_radius", "goal_radius", "waypoint_radius", "walk_timeout_s",
                     "stall_timeout_s", "orca_time_horizon", "orca_obstacle_time_horizon",
                     "orca_neighbor_dist"):
            v = getattr(self, name)
            _check(f"humans.{name}", v, _finite(v) and v > 0, "a finite number > 0")
        for name in ("pref_noise", "start_clearance", "start_separation", "route_clearance"):
            v = getattr(self, name)
            _check(f"humans.{name}", v, _finite(v) and v >= 0, "a finite number >= 0")
        _check("humans.dwell_min_s", self.dwell_min_s, _finite(self.dwell_min_s)
               and 0 <= self.dwell_min_s <= self.dwell_max_s, "0 <= dwell_min_s <= dwell_max_s")
        _check("humans.avoid_robots", self.avoid_robots,
               self.avoid_robots in ("none", "seen", "all"), "'none', 'seen' or 'all'")
        _check("humans.n_stations", self.n_stations,
               isinstance(self.n_stations, int) and self.n_stations >= 2, "an integer >= 2")


@dataclass(frozen=True)
class SensorConfig:
    sigma0: float = 0.02  # [m] noise floor
    noise_alpha: float = 0.02  # α: σ(d) = σ0 + α·d² [1/m] (quadratic) or α/d² [m^3] (paper)
    noise_model: str = "quadratic"  # "quadratic" (default) or "paper" (literal α/d²)
    vel_sigma_ratio: float = 2.0  # σ_vel = ratio · σ_pos [1/s] (velocity estimates are noisier)
    perceived_factor: float = 1.0  # robot's self-assigned σ = factor · true σ
    max_range: float = 5.0  # [m] reliable people-detection range (inf allowed) (v0: 6)
    sensor_hz: float = 10.0  # [Hz] perception rate
    confirm_s: float = 0.3  # [s] a new track is acted on after this long (tracker confirmation)
    paper_d_min: float = 0.5  # [m] the 'paper' model's distance clamp (α/d² for d >= d_min)

    def validate(self) -> None:
        _check("sensors.sigma0", self.sigma0, _finite(self.sigma0) and self.sigma0 > 0,
               "a finite number > 0")
        _check("noise_alpha", self.noise_alpha, _finite(self.noise_alpha)
               and self.noise_alpha >= 0, "a finite number >= 0")
        _check("sensors.noise_model", self.noise_model, self.noise_model in ("quadratic", "paper"),
               "'quadratic' or 'paper'")
        _check("sensors.confirm_s", self.confirm_s, _finite(self.confirm_s)
               and self.confirm_s >= 0, "a finite number >= 0")
        for name in ("vel_sigma_ratio", "perceived_factor", "sensor_hz", "paper_d_min"):
            v = getattr(self, name)
            _check(f"sensors.{name}", v, _finite(v) and v > 0, "a finite number > 0")
        _check("sensors.max_range", self.max_range, isinstance(self.max_range, int | float)
               and self.max_range > 0, "a number > 0 (inf allowed)")


@dataclass(frozen=True)
class BeliefConfig:
    process_noise: float = 0.5  # q [m^2/s^3] white-noise-acceleration spectral density
    prior_pos_sigma: float = 50.0  # [m] broad prior of a never-seen human
    prior_vel_sigma: float = 2.0  # [m/s]

    def validate(self) -> None:
        for name in ("process_noise", "prior_pos_sigma", "prior_vel_sigma"):
            v = getattr(self, name)
            _check(f"belief.{name}", v, _finite(v) and v > 0, "a finite number > 0")


@dataclass(frozen=True)
class NavConfig:
    horizon_s: float = 4.0  # [s] t_H: constant-velocity prediction horizon
    k_sigma: float = 1.5  # safety radius += k·σ of the belief (the confidence threshold)
    safety_margin: float = 0.15  # [m] extra clearance on top of the radii
    conflict_sigma_cap: float = 1.5  # [m] beliefs vaguer than this are handled by reach, not CV
    track_timeout_s: float = 1.0  # [s] older beliefs are handled by reach, not CV prediction
    corner_speed: float = 0.3  # [m/s] creep speed past a blind spot after the stop
    corner_stop_s: float = 4.0  # [s] stop at a blind intersection before creeping on (v0: 2)
    corner_lookahead: float = 4.0  # [m] path distance checked for blind spots
    corner_probe: float = 2.5  # [m] lateral probe distance that defines a blind spot
    reach_speed: float = 1.5  # [m/s] walking speed bounding where a lost worker can be
    corner_risk: float = 0.06  # believed chance of a hidden worker at a blind spot that slows
    watchdog_s: float = 6.0  # [s] robot-robot yield longer than this -> pass through
    replan_s: float = 0.5  # [s] how often robots check their route against believed blockers
    blocker_memory_s: float = 10.0  # [s] a picking worker is believed there this long unseen
    wait_estimate_s: float = 6.0  # [s] expected wait behind a picker; longer detours are refused
    # anticipation c in [0, 1): a conflict predicted within horizon_s beyond stopping distance
    # slows the robot to v_max·(1 - c·σ/(σ + R0)) at the conflict point, σ the prediction's
    # uncertainty there (capped at anticipation_sigma_cap); 0 = off (world v0)
    anticipation: float = 0.0
    anticipation_sigma_cap: float = 3.0  # [m]
    prediction_dt: float = 0.25  # [s] time step of the constant-velocity conflict check
    speed_levels: int = 10  # speed tuning tries v_max·k/speed_levels, k = speed_levels ... 0
    behind_tolerance: float = 0.2  # [m] a conflict this far behind the robot now is ignored
    corner_step: float = 0.25  # [m] spacing of the path samples probed for blind spots
    reach_margin: float = 0.5  # [m] added to the reach radius of a worker out of view
    robot_gap: float = 0.1  # [m] a yielding robot stops this short of the predicted conflict
    watchdog_pass_s: float = 3.0  # [s] a released robot passes through robots this long
    picking_speed: float = 0.3  # [m/s] a believed worker slower than this is picking (blocks)
    blocker_sigma: float = 0.75  # [m] ... if believed this precisely (route choice)
    replan_clearance: float = 0.1  # [m] extra clearance of a detour around believed pickers
    # measurement definitions (metrics; they do not change what the robots do):
    slowdown_fraction: float = 0.9  # slowdown time: the avoidance cap below this · v_max
    surprise_radius: float = 2.5  # [m] a surprise: a worker first seen this close ...
    surprise_speed: float = 0.3  # [m/s] ... by a robot driving faster than this ...
    surprise_memory_s: float = 1.0  # [s] ... that knew nothing of it for this long
    oracle: bool = False  # analysis only: every robot believes the true human states (bound)

    def validate(self) -> None:
        _check("horizon_s", self.horizon_s, _finite(self.horizon_s) and 0 < self.horizon_s <= 30,
               "0 < horizon_s <= 30")
        for name in ("k_sigma", "safety_margin", "conflict_sigma_cap", "track_timeout_s",
                     "corner_speed", "corner_lookahead", "corner_probe", "reach_speed",
                     "corner_risk", "corner_stop_s", "watchdog_s", "replan_s", "blocker_memory_s",
                     "wait_estimate_s", "anticipation_sigma_cap", "behind_tolerance",
                     "reach_margin", "robot_gap", "watchdog_pass_s", "picking_speed",
                     "blocker_sigma", "replan_clearance", "surprise_radius", "surprise_speed",
                     "surprise_memory_s"):
            v = getattr(self, name)
            _check(f"nav.{name}", v, _finite(v) and v >= 0, "a finite number >= 0")
        for name in ("prediction_dt", "corner_step"):
            v = getattr(self, name)
            _check(f"nav.{name}", v, _finite(v) and v > 0, "a finite number > 0")
        _check("nav.speed_levels", self.speed_levels, isinstance(self.speed_levels, int)
               and not isinstance(self.speed_levels, bool) and self.speed_levels >= 1,
               "an integer >= 1")
        _check("nav.slowdown_fraction", self.slowdown_fraction, _finite(self.slowdown_fraction)
               and 0 < self.slowdown_fraction <= 1, "a number in (0, 1]")
        _check("nav.anticipation", self.anticipation, _finite(self.anticipation)
               and 0 <= self.anticipation < 1, "a number in [0, 1)")


@dataclass(frozen=True)
class CommConfig:
    comm_hz: float = 5.0  # [Hz] f: communication cycles per second (one env.step per cycle)
    bandwidth: float = 15.0  # B: budget per cycle [bandwidth units]; inf = unlimited (v0: 60)
    latency_s: float = 0.0  # [s] delivery delay (rounded up to whole physics steps)
    beta_base: float = 1.0  # base cost of one pairwise message
    beta_dist: float = 0.05  # cost per metre between sender and receiver
    beta_occl: float = 1.0  # extra cost when sender and receiver cannot see each other

    def validate(self) -> None:
        _check("comm_hz", self.comm_hz, _finite(self.comm_hz) and 0 < self.comm_hz <= 100,
               "0 < comm_hz <= 100")
        _check("bandwidth", self.bandwidth, isinstance(self.bandwidth, int | float)
               and not math.isnan(self.bandwidth) and self.bandwidth >= 0, ">= 0 (inf allowed)")
        _check("latency_s", self.latency_s, _finite(self.latency_s) and 0 <= self.latency_s <= 10,
               "0 <= latency_s <= 10")
        _check("comm.beta_base", self.beta_base, _finite(self.beta_base) and self.beta_base > 0,
               "a finite number > 0")
        for name in ("beta_dist", "beta_occl"):
            v = getattr(self, name)
            _check(f"comm.{name}", v, _finite(v) and v >= 0, "a finite number >= 0")


@dataclass(frozen=True)
class RewardConfig:
    time: float = -1.0  # [1/s] per second, per robot not at its goal
    collision: float = -10.0  # per collision (a contact while the robot moves)
    goal: float = 5.0  # once per robot reaching its goal
    # per bandwidth unit *admitted* by the channel this cycle (the cost of the messages sent,
    # whether or not they are delivered yet; 0: the budget is the constraint)
    comm: float = 0.0

    def validate(self) -> None:
        for name in ("time", "collision", "goal", "comm"):
            v = getattr(self, name)
            _check(f"reward.{name}", v, _finite(v), "a finite number")


@dataclass(frozen=True)
class EnvConfig:
    """Complete configuration of the warehouse environment (see README env card)."""

    world: WorldConfig = field(default_factory=WorldConfig)
    robots: RobotConfig = field(default_factory=RobotConfig)
    humans: HumanConfig = field(default_factory=HumanConfig)
    sensors: SensorConfig = field(default_factory=SensorConfig)
    belief: BeliefConfig = field(default_factory=BeliefConfig)
    nav: NavConfig = field(default_factory=NavConfig)
    comm: CommConfig = field(default_factory=CommConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    max_time_s: float = 200.0  # [s] truncation
    flat_observation: bool = False  # True: observation is one flat Box (SB3); else Dict
    debug: bool = False  # check invariants every cycle (slower)

    # ------------------------------------------------------------------ derived
    @property
    def n_robots(self) -> int:
        return self.robots.n_robots

    @property
    def n_humans(self) -> int:
        return self.humans.n_humans

    # the config is frozen (its parts too), so the derived counts the env reads every step
    # are computed once per instance (cached_property writes the instance __dict__, which
    # dataclass equality, hashing and the field-based serialization below never read)
    @functools.cached_property
    def substeps(self) -> int:
        """Physics steps per communication cycle (δt / Δt, rounded)."""
        return max(1, round(1.0 / (self.comm.comm_hz * self.world.dt)))

    @functools.cached_property
    def cycle_s(self) -> float:
        return self.substeps * self.world.dt

    @functools.cached_property
    def max_cycles(self) -> int:
        return math.ceil(self.max_time_s / self.cycle_s)

    # ------------------------------------------------------------------ (de)serialization
    def validate(self) -> EnvConfig:
        for section in (self.world, self.robots, self.humans, self.sensors, self.belief,
                        self.nav, self.comm, self.reward):
            section.validate()
        _check("max_time_s", self.max_time_s, _finite(self.max_time_s) and self.max_time_s > 0,
               "a finite number > 0")
        return self

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def flat_dict(self) -> dict[str, Any]:
        """All fields as ``section.field`` keys (for benchmark CSV rows)."""
        out: dict[str, Any] = {}
        for key, value in self.to_dict().items():
            if isinstance(value, dict):
                for sub, v in value.items():
                    out[f"{key}.{sub}"] = v
            else:
                out[key] = value
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None = None, **overrides: Any) -> EnvConfig:
        return cls().replace(**(data or {}), **overrides)

    def replace(self, **changes: Any) -> EnvConfig:
        """Return a validated copy. Keys may be flat names (``bandwidth``), dotted paths
        (``comm.bandwidth``) or section dicts (``comm={"bandwidth": 5}``)."""
        sections = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        top_level = [k for k, v in sections.items() if not dataclasses.is_dataclass(v)]
        top: dict[str, Any] = {}
        nested: dict[str, dict[str, Any]] = {}
        if "max_cycles" in changes:  # PettingZoo's name for the cycle cap
            return self._replace_max_cycles(dict(changes))
        for key, value in changes.items():
            if key in FLAT_KEYS:
                sec, sub = FLAT_KEYS[key]
                nested.setdefault(sec, {})[sub] = value
            elif "." in key:
                sec, sub = key.split(".", 1)
                nested.setdefault(sec, {})[sub] = value
            elif key in sections and dataclasses.is_dataclass(sections[key]):
                if not isinstance(value, dict):
                    raise ValueError(f"config section {key!r} must be a dict, got {value!r}")
                nested.setdefault(key, {}).update(value)
            elif key in sections:
                top[key] = value
            else:
                raise ValueError(
                    f"unknown config key {key!r}; allowed: {sorted(FLAT_KEYS)}, sections "
                    f"{sorted(k for k, v in sections.items() if dataclasses.is_dataclass(v))} "
                    f"or top-level fields {sorted(top_level)}"
                )
        for sec, subs in nested.items():
            if sec not in sections or not dataclasses.is_dataclass(sections[sec]):
                raise ValueError(
                    f"unknown config section {sec!r} (in key {sec}.{next(iter(subs))})")
            names = {f.name for f in dataclasses.fields(sections[sec])}
            for sub in subs:
                if sub not in names:
                    raise ValueError(f"unknown config key {sec + '.' + sub!r}; allowed: "
                                     f"{sorted(names)}")
            top[sec] = dataclasses.replace(sections[sec], **subs)
        return dataclasses.replace(self, **top).validate()

    def _replace_max_cycles(self, changes: dict[str, Any]) -> EnvConfig:
        """``replace(max_cycles=N, ...)``: the other changes, then ``max_time_s`` set so that
        the episode is truncated after exactly N cycles (``max_time_s = N * cycle_s``)."""
        cycles = changes.pop("max_cycles")
        if "max_time_s" in changes:
            raise ValueError(f"max_cycles = {cycles!r} and max_time_s = "
                             f"{changes['max_time_s']!r} both given; allowed: one of them "
                             f"(max_cycles is an alias of max_time_s / cycle_s)")
        if isinstance(cycles, bool) or not isinstance(cycles, int) or cycles < 1:
            raise ValueError(f"config key 'max_cycles' = {cycles!r} is not allowed; allowed: "
                             f"an integer >= 1 (communication cycles per episode)")
        base = self.replace(**changes) if changes else self.validate()
        t = cycles * base.cycle_s
        while math.ceil(t / base.cycle_s) > cycles:  # floating-point round-up
            t = math.nextafter(t, 0.0)
        return dataclasses.replace(base, max_time_s=t).validate()


#: Flat override names (the paper's swept parameters) -> (section, field).
FLAT_KEYS: dict[str, tuple[str, str]] = {
    "n_robots": ("robots", "n_robots"),
    "n_humans": ("humans", "n_humans"),
    "n_walls": ("world", "n_walls"),
    "noise_alpha": ("sensors", "noise_alpha"),
    "noise_model": ("sensors", "noise_model"),
    "latency_s": ("comm", "latency_s"),
    "comm_hz": ("comm", "comm_hz"),
    "bandwidth": ("comm", "bandwidth"),
    "horizon_s": ("nav", "horizon_s"),
    "ascii_map": ("world", "ascii_map"),
}


#: Named world versions: config overrides that rebuild each published world on top of the
#: installed defaults (``EnvConfig.from_dict(WORLDS["v0"])``, ``parallel_env(**WORLDS["v0"])``,
#: ``python -m iknap_bench.gate --world v0``, ``"world": "v0"`` in a benchmark preset). Every
#: field a later version changed is listed, so an old world stays exactly reproducible.
#:
#: * ``v0`` — the first release: 8 robots, 12 workers, B = 60 per cycle, 6 m sensing, 2 s stop
#:   at blind intersections, 3 s collision recovery. At its default the budget bound nothing
#:   and the selectors tied (README "World versions").
#: * ``v1`` — the installed defaults: 12 robots, 18 workers, B = 15, 5 m sensing, 4 s corner
#:   stop, 5 s recovery (chosen on training seeds so that *which* messages are sent matters).
WORLDS: dict[str, dict[str, Any]] = {
    "v0": {
        "n_robots": 8, "n_humans": 12, "bandwidth": 60.0,
        "sensors.max_range": 6.0, "nav.corner_stop_s": 2.0, "robots.recovery_s": 3.0,
        "nav.anticipation": 0.0, "humans.avoid_robots": "none",
    },
    "v1": {},
}
