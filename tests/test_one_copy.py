"""One copy of each fact: a constant, a layout, a loop is defined in one place and
imported everywhere else, so two copies can never disagree."""

from __future__ import annotations

import re
from pathlib import Path

import iknap_bench
import iknap_env
from iknap_env.config import EVAL_SEED_BASE

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("iknap_env", "policies", "benchmarks")


def _sources() -> dict[str, str]:
    return {str(p.relative_to(ROOT)): p.read_text(encoding="utf-8")
            for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def _defining(pattern: str) -> list[str]:
    rx = re.compile(pattern, re.MULTILINE)
    return [path for path, text in _sources().items() if rx.search(text)]


def test_the_evaluation_seed_base_is_defined_once() -> None:
    assert _defining(r"^EVAL_SEED_BASE\s*[:=]") == ["iknap_env/config.py"]
    assert iknap_env.EVAL_SEED_BASE is EVAL_SEED_BASE is iknap_bench.EVAL_SEED_BASE
    assert EVAL_SEED_BASE == 1_000_000  # changing it moves every evaluation scenario


def test_one_action_layout() -> None:
    for fn in ("receivers_of", "action_to_requests", "requests_to_actions", "agent_name"):
        assert _defining(rf"^def {fn}\(") == ["iknap_env/observations.py"], fn


def test_one_confidence_interval_routine() -> None:
    import scipy.stats

    from iknap_bench.report import describe, t_quantile

    assert _defining(r"^def t_quantile\(") == ["benchmarks/report.py"]
    assert not _defining(r"^def _t_two_sided\(")  # the hand-made CDF is gone
    for df in (1, 2, 19, 24, 10_000_000):
        assert t_quantile(df) == scipy.stats.t.ppf(0.975, df)
    s = describe([1.0, 2.0, 4.0])
    assert s.ci95 == scipy.stats.t.ppf(0.975, 2) * s.std / 3 ** 0.5


def test_one_episode_loop() -> None:
    """Only the episode loop (and the env adapter it drives) steps a simulation; nothing
    patches a class to time it."""
    cycling = _defining(r"\bsim\.cycle\(|\bself\.sim\.cycle\(")
    assert sorted(cycling) == ["iknap_env/env.py", "policies/episode.py"], cycling
    assert not _defining(r"^\s*Channel\.admit\s*=")
    assert not _defining(r"simulation_module\.\w+\s*=")


def test_render_imports_no_env() -> None:
    text = (ROOT / "iknap_env" / "render.py").read_text(encoding="utf-8")
    assert "iknap_env.env" not in text and "parallel_env" not in text


def test_every_config_field_is_read_outside_the_config() -> None:
    """A tunable constant lives in the config and is read from it (no field that reaches
    nothing, and so no constant left behind in code under a config field's name)."""
    from iknap_env.config import EnvConfig

    src = "\n".join(text for path, text in _sources().items()
                    if path.startswith("iknap_env/") and path != "iknap_env/config.py")
    from iknap_env.perception import noise

    by_name = {p for model in noise.names() for p in noise.get(model).params}  # the models'
    unread = [key for key in EnvConfig().flat_dict()
              if not re.search(rf"\.{key.rpartition('.')[2]}\b", src)
              and not (key.startswith("sensors.") and key.rpartition(".")[2] in by_name)]
    assert unread == []


def test_subsystem_parameters_come_from_the_config() -> None:
    """One from_config per subsystem; the parameter objects have no defaults of their own
    (two copies of the defaults once disagreed)."""
    import dataclasses

    from iknap_env.config import EnvConfig
    from iknap_env.nav.avoidance import AvoidanceParams
    from iknap_env.nav.control import ControlParams
    from iknap_env.perception.sensors import SensorParams
    from iknap_env.perception.tick import SenseParams
    from iknap_env.sim.crowd import CrowdParams
    from iknap_env.sim.robots import DriveParams
    from iknap_env.simulation import Simulation

    cfg = EnvConfig().replace(**{"sensors.noise_alpha": 0.07, "robots.emergency_decel": 2.5,
                                 "humans.orca_neighbor_dist": 4.0, "nav.speed_levels": 7})
    sim = Simulation(cfg)
    built = {DriveParams: sim.drive, AvoidanceParams: sim.avoid, SensorParams: sim.sensor,
             CrowdParams: sim.crowd_params, ControlParams: sim.control_params,
             SenseParams: sim.sense_params}
    for cls, value in built.items():
        assert value == cls.from_config(cfg), cls.__name__
        if dataclasses.is_dataclass(cls):
            assert all(f.default is dataclasses.MISSING for f in dataclasses.fields(cls)), cls
        else:  # a NamedTuple (what numba kernels take)
            assert cls._field_defaults == {}, cls.__name__
    assert sim.sensor.coef[1] == 0.07 and sim.drive.emergency_decel == 2.5
    assert sim.crowd_params.neighbor_dist == 4.0 and sim.avoid.speed_levels == 7


def test_state_is_typed_and_kernels_take_groups() -> None:
    """Navigation and perception own their state as typed objects; the control tick takes
    grouped parameters (a swapped pair of floats cannot pass silently between groups)."""
    import inspect

    import numpy as np

    from iknap_env.config import EnvConfig
    from iknap_env.nav.control import NavState, TickStats, control_tick
    from iknap_env.perception.tick import Tracks, sense_tick
    from iknap_env.simulation import Simulation

    assert len(inspect.signature(control_tick.py_func).parameters) <= 12
    assert len(inspect.signature(sense_tick.py_func).parameters) <= 12
    sim = Simulation(EnvConfig().replace(n_robots=3, n_humans=8,
                                         **{"sensors.max_range": float("inf")}))
    sim.reset(np.random.default_rng(0))
    assert isinstance(sim.nav, NavState) and isinstance(sim.tracks, Tracks)
    assert isinstance(sim._tick_stats, TickStats)
    nav, tracks = sim.nav, sim.tracks
    assert nav.cap.shape == (3,) and tracks.visible.shape == (3, 8)
    for _ in range(20):
        sim.cycle(np.zeros((3, 3, 8), dtype=bool))
    # the ticks write the state objects in place: the ones the simulation holds are live
    assert sim.nav is nav and sim.tracks is tracks
    assert tracks.visible.any() and np.isfinite(tracks.last_obs_time).any()
    assert np.isfinite(tracks.track_since).any() and np.any(sim.speed > 0)
