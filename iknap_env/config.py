"""Environment configuration: frozen nested dataclasses with units and validated ranges.

Every field documents its unit. ``EnvConfig.from_dict`` accepts a nested dict (as produced by
``to_dict``) and/or the flat names of the paper's swept parameters (``FLAT_KEYS``); unknown keys
raise ``ValueError`` naming the key. Derived quantities are properties, never stored fields.
Variants are made with ``EnvConfig.replace(**flat_or_nested)``.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import json
import math
import numbers
from collections.abc import Sequence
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
    "parse_override_value",
    "parse_overrides",
    "RENAMED_KEYS",
    "EVAL_SEED_BASE",
    "ENV_NAME",
    "REWARD_MODES",
]

#: The seed space of scenarios (``env.reset(seed)``): training uses seeds 0 ...
#: EVAL_SEED_BASE - 1, evaluation (every benchmark, gate and study) EVAL_SEED_BASE and above,
#: so a learned policy is never evaluated on a scenario it was trained on. The one copy.
EVAL_SEED_BASE = 1_000_000

#: The env's registered name (PettingZoo's ``metadata["name"]``, the window caption): its
#: version is the default scenario's (``EnvConfig.scenario``), which a test checks.
ENV_NAME = "iknap_warehouse_v1"

#: The values of ``reward.mode`` (iknap_env.rewards): one team reward, each robot's own
#: terms, or its own terms plus the credit of the messages it sent.
REWARD_MODES = ("team", "individual", "credit")


#: Bounds that keep every episode finite in time and memory, checked at construction (each
#: field's own range is in its section's ``validate``; these bound products of fields).
MAX_WORLD_M = 200.0  # [m] warehouse width and height (an ASCII map's extent too)
MAX_GRID_CELLS = 1_000_000  # occupancy-grid cells: ceil(width / res) * ceil(height / res)
MAX_ASCII_CHARS = 1_000_000  # characters of world.ascii_map
MAX_SHELF_ROWS = 500  # shelf rows of a generated layout
MAX_PHYSICS_STEPS = 2_000_000  # physics steps per episode (max_cycles * substeps)
MAX_SLOTS = 10_000_000  # n_robots**2 * n_humans: the selection/message/observation array size
#: [Hz] every rate (control, crowd, perception, communication) lies in [MIN_HZ, MAX_HZ]
MIN_HZ, MAX_HZ = 0.01, 1000.0


def _check(name: str, value: Any, ok: bool, allowed: str, *, type_ok: bool | None = None) -> None:
    """ValueError naming the field, the value and what is allowed; a value of the wrong type
    (a string where a number is wanted, ...) is reported as such, not as out of range.
    ``type_ok`` says whether the type is right; None guesses it from ``allowed``."""
    if not ok:
        if type_ok is None:
            wants_number = "string" not in allowed and "'" not in allowed
            type_ok = not wants_number or _is_real(value)
        shown = repr(value)
        if len(shown) > 120:  # an absurd value (a huge int, a long list) shown by its ends
            shown = f"{shown[:80]}...{shown[-20:]} ({len(shown)} characters)"
        if not type_ok:
            raise ValueError(f"config field {name!r} = {shown} has the wrong type "
                             f"({type(value).__name__}); allowed: {allowed}")
        raise ValueError(f"config field {name!r} = {shown} is out of range; allowed: {allowed}")


def _is_real(x: Any) -> bool:
    """A real number that is not a bool (``True`` is an int to Python, never a count here)."""
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def _finite(x: Any) -> bool:
    try:
        return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
    except OverflowError:  # an int too large for a float
        return False


def _same(a: Any, b: Any) -> bool:
    """Equal, NaN equal to NaN (config values compared field by field)."""
    return a == b or (isinstance(a, float) and isinstance(b, float) and a != a and b != b)


def _bound(x: float) -> str:
    return f"{x:g}"


def _number(name: str, value: Any, lo: float, hi: float, *, lo_open: bool = False,
            hi_open: bool = False, inf_ok: bool = False, unit: str = "") -> None:
    """``value`` must be a finite real number (not a bool) in the interval from ``lo`` to
    ``hi`` (open ends as flagged); ``inf_ok``: ``math.inf`` is allowed too."""
    is_inf = inf_ok and isinstance(value, float) and value == math.inf
    ok = is_inf or (_finite(value) and (value > lo if lo_open else value >= lo)
                    and (value < hi if hi_open else value <= hi))
    allowed = (f"a finite number in {'(' if lo_open else '['}{_bound(lo)}, {_bound(hi)}"
               f"{')' if hi_open else ']'}{' ' + unit if unit else ''}"
               f"{', or inf' if inf_ok else ''}")
    _check(name, value, ok, allowed, type_ok=_is_real(value))


def _integer(name: str, value: Any, lo: int, hi: int) -> None:
    """``value`` must be an int (not a bool) in [lo, hi]."""
    type_ok = isinstance(value, int) and not isinstance(value, bool)
    _check(name, value, type_ok and lo <= value <= hi, f"an integer in [{lo}, {hi}]",
           type_ok=type_ok)


def _flag(name: str, value: Any) -> None:
    """``value`` must be a bool (a string such as 'false' is truthy: never guessed)."""
    ok = isinstance(value, bool)
    _check(name, value, ok, "True or False (a bool)", type_ok=ok)


def _choice(name: str, value: Any, choices: tuple[str, ...]) -> None:
    ok = isinstance(value, str) and value in choices
    _check(name, value, ok, " or ".join(repr(c) for c in choices),
           type_ok=isinstance(value, str))


def _coerce_numbers(section: Any) -> None:
    """In place, at construction: a number given for a ``float`` field becomes a Python float
    and an integral number for an ``int`` field a Python int. Every numba kernel the config
    reaches is compiled for float64 arguments; an int (or a numpy float32) would compile a
    specialisation of its own in every process (10-40 s). Bools are left as they are, for
    ``validate`` to refuse."""
    for f in dataclasses.fields(section):
        v = getattr(section, f.name)
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            continue
        if f.type in ("float", float) and type(v) is not float:
            try:
                object.__setattr__(section, f.name, float(v))
            except OverflowError:  # an int too large for a float: validate refuses it
                pass
        elif f.type in ("int", int) and type(v) is not int and isinstance(v, numbers.Integral):
            object.__setattr__(section, f.name, int(v))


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

    def __post_init__(self) -> None:
        _coerce_numbers(self)

    def validate(self) -> None:
        for name in ("width", "height", "aisle_width", "shelf_depth", "cross_aisle_width",
                     "margin", "wall_thickness", "ascii_cell"):
            _number(f"world.{name}", getattr(self, name), 0, MAX_WORLD_M, lo_open=True, unit="m")
        _number("world.grid_resolution", self.grid_resolution, 0.01, 10, unit="m")
        _number("world.dt", self.dt, 1e-4, 0.05, unit="s")
        _integer("n_walls", self.n_walls, 0, 50)
        _integer("world.n_cross_aisles", self.n_cross_aisles, 0, 10)
        is_str = isinstance(self.ascii_map, str)
        _check("world.ascii_map", self.ascii_map, self.ascii_map is None or is_str,
               "None or a string", type_ok=self.ascii_map is None or is_str)
        if isinstance(self.ascii_map, str):
            _check("world.ascii_map", f"<{len(self.ascii_map)} characters>",
                   len(self.ascii_map) <= MAX_ASCII_CHARS,
                   f"at most {MAX_ASCII_CHARS} characters", type_ok=True)
        width, height = self.extent()
        if self.ascii_map is not None:
            _check("world.ascii_map", f"<a map of {width:g} x {height:g} m>",
                   max(width, height) <= MAX_WORLD_M,
                   f"columns and rows * ascii_cell <= {MAX_WORLD_M:g} m", type_ok=True)
        res = self.grid_resolution
        cells = math.ceil(width / res) * math.ceil(height / res)
        _check("world.grid_resolution", res, cells <= MAX_GRID_CELLS,
               f"a resolution giving at most {MAX_GRID_CELLS} grid cells (this one gives {cells} "
               f"for {width:g} x {height:g} m)", type_ok=True)
        if self.ascii_map is None:
            period = self.shelf_depth + self.aisle_width
            rows = (self.width - 2 * self.margin + self.aisle_width) // period
            _check("world.aisle_width", self.aisle_width, rows <= MAX_SHELF_ROWS,
                   f"aisle_width + shelf_depth at least {self.width / (MAX_SHELF_ROWS + 1):g} m "
                   f"(at most {MAX_SHELF_ROWS} shelf rows in width {self.width:g} m)",
                   type_ok=True)

    def extent(self) -> tuple[float, float]:
        """[m] (width, height) of the warehouse: the fields, or the ASCII map's size."""
        if self.ascii_map is None:
            return self.width, self.height
        lines = [ln.strip() for ln in self.ascii_map.strip("\n").splitlines() if ln.strip()]
        cols = max((len(ln) for ln in lines), default=0)
        return cols * self.ascii_cell, len(lines) * self.ascii_cell


@dataclass(frozen=True)
class RobotConfig:
    n_robots: int = 12  # number of robots (agents)
    radius: float = 0.3  # [m]
    v_max: float = 1.5  # [m/s] cruise speed
    omega_max: float = 2.5  # [rad/s]
    accel_max: float = 1.0  # [m/s^2]
    decel_max: float = 1.0  # [m/s^2] braking used by avoidance
    goal_tolerance: float = 0.4  # [m]
    recovery_s: float = 5.0  # [s] stop after a collision
    emergency_decel: float = 2.0  # [m/s^2] braking of a protective (hard) stop
    protective_stop_s: float = 2.0  # [s] a hard stop holds the robot this long (safety reset)
    min_goal_distance: float = 15.0  # [m] straight-line start-goal distance at least
    control_hz: float = 10.0  # [Hz] navigation/control rate
    lookahead: float = 0.8  # [m] pure-pursuit lookahead distance along the path
    heading_gain: float = 3.0  # [1/s] turn rate per radian of heading error
    turn_in_place_angle: float = 1.0  # [rad] heading error above which it turns on the spot
    stop_speed: float = 0.05  # [m/s] slower counts as stopped (corner stop; a yield cap below)
    collision_speed: float = 0.1  # [m/s] a contact while faster than this is a collision
    goal_approach_speed: float = 0.1  # [m/s] speed floor of the final braking to the goal
    protective_field: float = 0.2  # [m] protective field ahead at standstill (+ v²/(2·a_emerg.))
    protective_field_width: float = 0.1  # [m] its half-width beyond the two radii
    protective_min_speed: float = 0.3  # [m/s] only a robot faster than this makes a hard stop
    start_clearance: float = 0.1  # [m] beyond the radius: starts, goals and first paths
    start_separation: float = 1.5  # [m] starts (and goals) at least this far apart

    def __post_init__(self) -> None:
        _coerce_numbers(self)

    def validate(self) -> None:
        _integer("n_robots", self.n_robots, 1, 256)
        positive = {"radius": (10, "m"), "v_max": (20, "m/s"), "omega_max": (100, "rad/s"),
                    "accel_max": (100, "m/s^2"), "decel_max": (100, "m/s^2"),
                    "goal_tolerance": (100, "m"), "lookahead": (100, "m"),
                    "heading_gain": (1000, "1/s"), "turn_in_place_angle": (10, "rad")}
        for name, (hi, unit) in positive.items():
            _number(f"robots.{name}", getattr(self, name), 0, hi, lo_open=True, unit=unit)
        _number("robots.control_hz", self.control_hz, MIN_HZ, MAX_HZ, unit="Hz")
        _number("robots.emergency_decel", self.emergency_decel, self.decel_max, 100,
                unit="m/s^2 (at least decel_max)")
        non_negative = {"recovery_s": (3600, "s"), "protective_stop_s": (3600, "s"),
                        "min_goal_distance": (1000, "m"), "stop_speed": (100, "m/s"),
                        "collision_speed": (100, "m/s"), "goal_approach_speed": (100, "m/s"),
                        "protective_min_speed": (100, "m/s"), "protective_field": (100, "m"),
                        "protective_field_width": (100, "m"), "start_clearance": (100, "m"),
                        "start_separation": (100, "m")}
        for name, (hi, unit) in non_negative.items():
            _number(f"robots.{name}", getattr(self, name), 0, hi, unit=unit)


@dataclass(frozen=True)
class HumanConfig:
    n_humans: int = 18  # number of human workers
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
    stall_progress: float = 0.3  # [m] progress towards the waypoint a walker must make per
    # stall_timeout_s (less: it is stalled, re-routed, then given a new goal)
    slow_radius: float = 1.0  # [m] the preferred speed ramps down within this of the station
    min_turn_speed: float = 0.1  # [m/s] max_omega_deg limits turning only above this speed
    orca_max_neighbors: int = 10  # ORCA considers at most this many nearest agents
    orca_time_horizon: float = 2.0  # [s] ORCA horizon against other agents
    orca_obstacle_time_horizon: float = 0.5  # [s] ORCA horizon against shelves and walls
    orca_neighbor_dist: float = 5.0  # [m] ORCA considers agents within this distance
    start_clearance: float = 0.1  # [m] beyond the radius: free space a worker starts in
    start_separation: float = 1.0  # [m] workers start at least this far apart (and from robots)
    route_clearance: float = 0.05  # [m] beyond the radius: workers are routed with this much
    # clearance, and every station must be reachable with it

    def __post_init__(self) -> None:
        _coerce_numbers(self)

    def validate(self) -> None:
        _integer("n_humans", self.n_humans, 0, 10_000)
        positive = {"radius": (10, "m"), "pref_speed": (100, "m/s"), "max_speed": (100, "m/s"),
                    "max_accel": (1000, "m/s^2"), "max_omega_deg": (36_000, "deg/s"),
                    "picking_radius": (100, "m"), "goal_radius": (100, "m"),
                    "waypoint_radius": (100, "m"), "walk_timeout_s": (3600, "s"),
                    "stall_timeout_s": (3600, "s"), "orca_time_horizon": (100, "s"),
                    "orca_obstacle_time_horizon": (100, "s"), "orca_neighbor_dist": (1000, "m"),
                    "stall_progress": (100, "m"), "slow_radius": (100, "m")}
        for name, (hi, unit) in positive.items():
            _number(f"humans.{name}", getattr(self, name), 0, hi, lo_open=True, unit=unit)
        _number("humans.min_turn_speed", self.min_turn_speed, 0, 100, unit="m/s")
        _integer("humans.orca_max_neighbors", self.orca_max_neighbors, 1, 1000)
        _number("humans.crowd_hz", self.crowd_hz, MIN_HZ, MAX_HZ, unit="Hz")
        non_negative = {"pref_noise": (100, "m/s"), "start_clearance": (100, "m"),
                        "start_separation": (100, "m"), "route_clearance": (100, "m")}
        for name, (hi, unit) in non_negative.items():
            _number(f"humans.{name}", getattr(self, name), 0, hi, unit=unit)
        _number("humans.dwell_max_s", self.dwell_max_s, 0, 3600, unit="s")
        _number("humans.dwell_min_s", self.dwell_min_s, 0, self.dwell_max_s,
                unit="s (at most dwell_max_s)")
        _choice("humans.avoid_robots", self.avoid_robots, ("none", "seen", "all"))
        _integer("humans.n_stations", self.n_stations, 2, 10_000)


@dataclass(frozen=True)
class SensorConfig:
    sigma0: float = 0.02  # [m] noise floor
    noise_alpha: float = 0.02  # α: σ(d) = σ0 + α·d² [1/m] (quadratic) or α/d² [m^3] (paper)
    # a registered noise model (iknap_env.perception.noise): "quadratic" (default), "paper"
    # (the literal α/d²) or one a module registered
    noise_model: str = "quadratic"
    vel_sigma_ratio: float = 2.0  # σ_vel = ratio · σ_pos [1/s] (velocity estimates are noisier)
    perceived_factor: float = 1.0  # robot's self-assigned σ = factor · true σ
    max_range: float = 5.0  # [m] reliable people-detection range (inf allowed)
    sensor_hz: float = 10.0  # [Hz] perception rate
    confirm_s: float = 0.3  # [s] a new track is acted on after this long (tracker confirmation)
    paper_d_min: float = 0.5  # [m] the 'paper' model's distance clamp (α/d² for d >= d_min)

    def __post_init__(self) -> None:
        _coerce_numbers(self)

    def validate(self) -> None:
        _number("sensors.sigma0", self.sigma0, 0, 100, lo_open=True, unit="m")
        _number("noise_alpha", self.noise_alpha, 0, 100)
        # the registered noise models (above the config: imported when first validated)
        from iknap_env.perception import noise

        _choice("sensors.noise_model", self.noise_model, noise.names())
        model = noise.get(self.noise_model)
        for name in model.positive:  # fields without which sigma is 0 somewhere
            _check(f"sensors.{name}", getattr(self, name), getattr(self, name) > 0,
                   f"a number > 0 with noise_model = {model.name!r} ({model.doc})",
                   type_ok=True)
        _number("sensors.confirm_s", self.confirm_s, 0, 3600, unit="s")
        for name in ("vel_sigma_ratio", "perceived_factor"):
            _number(f"sensors.{name}", getattr(self, name), 0, 1000, lo_open=True)
        _number("sensors.sensor_hz", self.sensor_hz, MIN_HZ, MAX_HZ, unit="Hz")
        _number("sensors.paper_d_min", self.paper_d_min, 0, 100, lo_open=True, unit="m")
        _number("sensors.max_range", self.max_range, 0, 1000, lo_open=True, inf_ok=True, unit="m")


@dataclass(frozen=True)
class BeliefConfig:
    process_noise: float = 0.5  # q [m^2/s^3] white-noise-acceleration spectral density
    prior_pos_sigma: float = 50.0  # [m] broad prior of a never-seen human
    prior_vel_sigma: float = 2.0  # [m/s]

    def __post_init__(self) -> None:
        _coerce_numbers(self)

    def validate(self) -> None:
        bounds = {"process_noise": (10_000, "m^2/s^3"), "prior_pos_sigma": (10_000, "m"),
                  "prior_vel_sigma": (1000, "m/s")}
        for name, (hi, unit) in bounds.items():
            _number(f"belief.{name}", getattr(self, name), 0, hi, lo_open=True, unit=unit)


@dataclass(frozen=True)
class NavConfig:
    horizon_s: float = 4.0  # [s] t_H: constant-velocity prediction horizon
    k_sigma: float = 1.5  # safety radius += k·σ of the belief (the confidence threshold)
    safety_margin: float = 0.15  # [m] extra clearance on top of the radii
    conflict_sigma_cap: float = 1.5  # [m] beliefs vaguer than this are handled by reach, not CV
    track_timeout_s: float = 1.0  # [s] older beliefs are handled by reach, not CV prediction
    corner_speed: float = 0.3  # [m/s] creep speed past a blind spot after the stop
    corner_stop_s: float = 4.0  # [s] stop at a blind intersection before creeping on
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
    prediction_sigma_cap: float = 1.0  # [m] cap of the prediction σ(t) in the safety radius of
    # the conflict check that sets the speed (k_sigma·σ; anticipation has its own cap)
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

    def __post_init__(self) -> None:
        _coerce_numbers(self)

    def validate(self) -> None:
        _number("horizon_s", self.horizon_s, 0, 30, lo_open=True, unit="s")
        # the sample spacings bound the work of one check: <= 3,000 prediction steps and
        # <= 10,000 corner probes per robot and control tick
        _number("nav.prediction_dt", self.prediction_dt, 0.01, 10, unit="s")
        _number("nav.corner_step", self.corner_step, 0.01, 10, unit="m")
        bounds = {"k_sigma": (100, ""), "safety_margin": (100, "m"),
                  "conflict_sigma_cap": (1000, "m"), "track_timeout_s": (3600, "s"),
                  "corner_speed": (100, "m/s"), "corner_stop_s": (3600, "s"),
                  "corner_lookahead": (100, "m"), "corner_probe": (100, "m"),
                  "reach_speed": (100, "m/s"), "corner_risk": (1, "(a probability)"),
                  "watchdog_s": (3600, "s"), "replan_s": (3600, "s"),
                  "blocker_memory_s": (3600, "s"), "wait_estimate_s": (3600, "s"),
                  "anticipation_sigma_cap": (1000, "m"), "prediction_sigma_cap": (1000, "m"),
                  "behind_tolerance": (100, "m"),
                  "reach_margin": (100, "m"), "robot_gap": (100, "m"),
                  "watchdog_pass_s": (3600, "s"), "picking_speed": (100, "m/s"),
                  "blocker_sigma": (1000, "m"), "replan_clearance": (100, "m"),
                  "surprise_radius": (1000, "m"), "surprise_speed": (100, "m/s"),
                  "surprise_memory_s": (3600, "s")}
        for name, (hi, unit) in bounds.items():
            _number(f"nav.{name}", getattr(self, name), 0, hi, unit=unit)
        _integer("nav.speed_levels", self.speed_levels, 1, 1000)
        _number("nav.slowdown_fraction", self.slowdown_fraction, 0, 1, lo_open=True)
        _number("nav.anticipation", self.anticipation, 0, 1, hi_open=True)
        _flag("nav.oracle", self.oracle)


@dataclass(frozen=True)
class CommConfig:
    comm_hz: float = 5.0  # [Hz] f: communication cycles per second (one env.step per cycle)
    bandwidth: float = 15.0  # B: budget per cycle [bandwidth units]; inf = unlimited
    latency_s: float = 0.0  # [s] delivery delay (rounded up to whole physics steps)
    beta_base: float = 1.0  # base cost of one pairwise message
    beta_dist: float = 0.05  # cost per metre between sender and receiver
    beta_occl: float = 1.0  # extra cost when sender and receiver cannot see each other

    def __post_init__(self) -> None:
        _coerce_numbers(self)

    def validate(self) -> None:
        _number("comm_hz", self.comm_hz, MIN_HZ, 100, unit="Hz")
        _number("bandwidth", self.bandwidth, 0, 1e9, inf_ok=True)
        _number("latency_s", self.latency_s, 0, 10, unit="s")
        _number("comm.beta_base", self.beta_base, 0, 1e6, lo_open=True)
        for name in ("beta_dist", "beta_occl"):
            _number(f"comm.{name}", getattr(self, name), 0, 1e6)


@dataclass(frozen=True)
class RewardConfig:
    time: float = -1.0  # [1/s] per second, per robot not at its goal
    collision: float = -10.0  # per collision (a contact while the robot moves)
    goal: float = 5.0  # once per robot reaching its goal
    # per bandwidth unit *admitted* by the channel this cycle (the cost of the messages sent,
    # whether or not they are delivered yet; 0: the budget is the constraint)
    comm: float = 0.0
    # "team": every robot gets the team reward (the components above, time and goal averaged
    # over the team); "individual": each robot gets its own time, collision and goal terms and
    # the comm term of the messages it sent; "credit": the individual terms, the collision
    # term times credit_collision_scale, plus the credit of the messages it sent
    # (iknap_env.rewards)
    mode: str = "team"
    # [1/m] credit mode: per metre of position error a delivered message removed from its
    # receiver's belief about a worker near the receiver's next path
    credit: float = 0.5
    credit_radius_m: float = 5.0  # [m] "near the path", and the cap of a belief's error
    credit_lookahead_m: float = 8.0  # [m] how much of the receiver's remaining path counts
    # credit mode: factor on the collision term (1: the team's weight per collision)
    credit_collision_scale: float = 0.25

    def __post_init__(self) -> None:
        _coerce_numbers(self)

    def validate(self) -> None:
        for name in ("time", "collision", "goal", "comm", "credit"):
            _number(f"reward.{name}", getattr(self, name), -1e6, 1e6)
        _number("reward.credit_radius_m", self.credit_radius_m, 0, 1e3, lo_open=True, unit="m")
        _number("reward.credit_lookahead_m", self.credit_lookahead_m, 0, 1e3, unit="m")
        _number("reward.credit_collision_scale", self.credit_collision_scale, 0, 1e3)
        _choice("reward.mode", self.mode, REWARD_MODES)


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
    # the world this config belongs to (iknap_env.scenarios): its overrides are the base that
    # every other value here is changed from; "v1" = the installed defaults
    scenario: str = "v1"
    max_time_s: float = 200.0  # [s] truncation
    flat_observation: bool = False  # True: observation is one flat Box (SB3); else Dict
    debug: bool = False  # check invariants every cycle (slower)

    def __post_init__(self) -> None:
        _coerce_numbers(self)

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
        _number("max_time_s", self.max_time_s, 0, 3600, lo_open=True, unit="s")
        _flag("flat_observation", self.flat_observation)
        _flag("debug", self.debug)
        steps = self.max_cycles * self.substeps
        _check("max_time_s", self.max_time_s, steps <= MAX_PHYSICS_STEPS,
               f"at most {MAX_PHYSICS_STEPS} physics steps per episode (max_time_s / world.dt; "
               f"this one: {steps} at world.dt = {self.world.dt:g} s, comm_hz = "
               f"{self.comm.comm_hz:g} Hz)", type_ok=True)
        slots = self.n_robots ** 2 * self.n_humans
        _check("n_robots", self.n_robots, slots <= MAX_SLOTS,
               f"n_robots**2 * n_humans <= {MAX_SLOTS} (the size of the selection, message and "
               f"observation arrays; this one: {slots} with n_humans = {self.n_humans})",
               type_ok=True)
        from iknap_env import scenarios  # above the config: imported when first validated

        scenarios.get(self.scenario)  # ValueError naming the value and the available names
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
        """The config of ``data``'s scenario (key ``"scenario"``, default ``"v1"``) with the
        other keys of ``data`` and ``overrides`` changed on top of it."""
        return cls().replace(**(data or {}), **overrides)

    @classmethod
    def from_saved(cls, data: dict[str, Any]) -> EnvConfig:
        """The config of a saved record (``to_dict`` output, e.g. a training run's
        ``env_config``, or a dict of dotted keys) whose keys may carry the old names of
        ``RENAMED_KEYS``: each is read under its new name. ValueError when a record gives a
        key under both names with different values (neither would be kept silently)."""
        return cls.from_dict(_renamed(data))

    @classmethod
    def for_scenario(cls, name: str) -> EnvConfig:
        """The scenario's own config: the installed defaults with its ``overrides``."""
        from iknap_env import scenarios

        return cls()._replace_fields(scenario=name, **scenarios.get(name).overrides)

    def overrides(self) -> dict[str, Any]:
        """The dotted keys whose values differ from this config's scenario's own config
        (``EnvConfig.from_dict({"scenario": ..., **cfg.overrides()}) == cfg``)."""
        base = EnvConfig.for_scenario(self.scenario).flat_dict()
        return {k: v for k, v in self.flat_dict().items()
                if k != "scenario" and not _same(v, base[k])}

    def replace(self, **changes: Any) -> EnvConfig:
        """Return a validated copy. Keys may be flat names (``bandwidth``), dotted paths
        (``comm.bandwidth``) or section dicts (``comm={"bandwidth": 5}``). A new ``scenario``
        re-bases the config: the new scenario's own config, with what this config changed
        from its own scenario's carried over, then ``changes``."""
        if "scenario" in changes and changes["scenario"] != self.scenario:
            changes = dict(changes)
            name = changes.pop("scenario")
            if not isinstance(name, str):
                _check("scenario", name, False, "a scenario name (string)")
            carried = self.overrides()
            return EnvConfig.for_scenario(name).replace(**carried, **changes)
        return self._replace_fields(**changes)

    def _replace_fields(self, **changes: Any) -> EnvConfig:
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
                    old = f"{sec}.{sub}"
                    if old in RENAMED_KEYS:
                        raise ValueError(f"unknown config key {old!r}: its name is "
                                         f"{RENAMED_KEYS[old]!r} (same meaning and unit)")
                    raise ValueError(f"unknown config key {old!r}; allowed: "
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


#: Dotted config keys by an old name -> their name. An override under an old name is refused
#: with a message naming the new one; :meth:`EnvConfig.from_saved` reads a saved record's old
#: names as the new ones.
RENAMED_KEYS: dict[str, str] = {"robots.turn_in_place": "robots.turn_in_place_angle"}


def _renamed(data: dict[str, Any]) -> dict[str, Any]:
    """``data`` (nested sections and/or dotted keys) with the keys of ``RENAMED_KEYS`` under
    their new names; ValueError naming both when one key is given twice, differently."""
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    for old, new in RENAMED_KEYS.items():
        old_sec, old_sub = old.split(".", 1)
        new_sec, new_sub = new.split(".", 1)
        found: list[tuple[str, Any]] = []  # (name, value) of every spelling present
        for sec, sub, dotted in ((old_sec, old_sub, old), (new_sec, new_sub, new)):
            if isinstance(out.get(sec), dict) and sub in out[sec]:
                found.append((dotted, out[sec].pop(sub)))
            if dotted in out:
                found.append((dotted, out.pop(dotted)))
        if not found:
            continue
        name, value = found[0]
        for other, v in found[1:]:
            if not _same(v, value):
                raise ValueError(f"saved config gives {new!r} twice, differently: {name!r} = "
                                 f"{value!r} and {other!r} = {v!r} ({old!r} is its old name); "
                                 f"allowed: one value")
        out[new] = value
    return out


# ------------------------------------------------------------------- KEY=VALUE overrides
_OVERRIDE_EXAMPLE = "e.g. --set bandwidth=30 --set comm.beta_dist=0.1"


def parse_override_value(text: str) -> Any:
    """An override value (``--set KEY=VALUE``): ``inf`` / ``-inf`` / ``nan`` (any case, also
    JSON's ``Infinity`` and ``NaN``), ``none`` / ``null``, ``true`` / ``false``, JSON, a Python
    literal (``(64, 64)``), else the string itself."""
    low = text.strip().lower()
    if low in ("inf", "+inf", "infinity", "+infinity"):
        return math.inf
    if low in ("-inf", "-infinity"):
        return -math.inf
    if low in ("nan", "+nan", "-nan"):
        return math.nan
    if low in ("none", "null"):
        return None
    if low in ("true", "false"):
        return low == "true"
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        pass
    try:
        return ast.literal_eval(text.strip())
    except (ValueError, SyntaxError, MemoryError, RecursionError):
        return text.strip()


def _same_override(a: Any, b: Any) -> bool:
    return _same(a, b) and type(a) is type(b)


def parse_overrides(items: Sequence[str], validate: bool = True) -> dict[str, Any]:
    """``["bandwidth=30", "comm.beta_dist=0.1"]`` -> ``{"bandwidth": 30, "comm.beta_dist":
    0.1}`` (the items of ``--set``). ValueError for an item without ``=``, a key given twice
    with different values (``bandwidth`` and ``comm.bandwidth`` are one key) and, with
    ``validate``, a key or value :meth:`EnvConfig.from_dict` refuses (its message names the
    field, the value and what is allowed)."""
    out: dict[str, Any] = {}
    seen: dict[str, tuple[str, str]] = {}
    for item in items:
        key, eq, text = str(item).partition("=")
        key = key.strip()
        if not eq or not key:
            raise ValueError(f"--set {item!r} is malformed; allowed: KEY=VALUE, "
                             f"{_OVERRIDE_EXAMPLE}")
        value = parse_override_value(text)
        canon = ".".join(FLAT_KEYS[key]) if key in FLAT_KEYS else key
        if canon in seen and not _same_override(out[seen[canon][0]], value):
            first, first_text = seen[canon]
            raise ValueError(f"--set gives {canon!r} twice: {first}={first_text} and "
                             f"{key}={text.strip()}; allowed: one value per key")
        seen.setdefault(canon, (key, text.strip()))
        out[key] = value
    if validate:
        try:
            EnvConfig.from_dict(dict(out))
        except ValueError as exc:
            raise ValueError(f"--set: {exc}") from None
    return out
