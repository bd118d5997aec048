"""A sensor noise model added through its registry, in this one file: one decorated function
is all the config, the perception kernel and ``sensors.noise_sigma`` need."""

from __future__ import annotations

from collections.abc import Iterator

import numba
import numpy as np
import pytest

import iknap_env
from iknap_env.config import EnvConfig
from iknap_env.perception import noise
from iknap_env.perception.sensors import noise_sigma

NAME = "test_linear"


def linear(d: float, sigma0: float, alpha: float, _c2: float, _c3: float) -> float:
    """σ = σ0 + α·d: noise growing linearly with distance."""
    return sigma0 + alpha * d


@pytest.fixture
def linear_model() -> Iterator[noise.NoiseModel]:
    model = noise.register_noise_model(NAME, params=("sigma0", "noise_alpha"),
                                       positive=("noise_alpha",), doc="σ0 + α·d")(linear)
    yield model
    noise.unregister(NAME)


def test_the_config_names_a_registered_model(linear_model: noise.NoiseModel) -> None:
    cfg = EnvConfig().replace(noise_model=NAME, noise_alpha=0.1)
    assert cfg.sensors.noise_model == NAME
    with pytest.raises(ValueError, match=r"'sensors.noise_alpha' = 0.0 .*> 0 with noise_model "
                                         r"= 'test_linear' \(σ0 \+ α·d\)"):
        EnvConfig().replace(noise_model=NAME, noise_alpha=0.0)
    with pytest.raises(ValueError, match=r"'cubic' .*'quadratic' or 'paper' or 'test_linear'"):
        EnvConfig().replace(noise_model="cubic")
    d = np.array([0.0, 1.0, 4.0])
    assert noise_sigma(d, NAME, (0.02, 0.1)).tolist() == (0.02 + 0.1 * d).tolist()


def test_an_unregistered_model_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match=r"'test_linear' is out of range; allowed: "
                                         r"'quadratic' or 'paper'"):
        EnvConfig().replace(noise_model=NAME)


def test_registration_errors_name_the_problem(linear_model: noise.NoiseModel) -> None:
    with pytest.raises(ValueError, match="already registered"):
        noise.register_noise_model(NAME, params=("sigma0",))(linear)
    with pytest.raises(ValueError, match="at most 4"):
        noise.register_noise_model("wide", params=("a", "b", "c", "d", "e"))(linear)
    with pytest.raises(ValueError, match=r"names \['max_range'\], not in params"):
        noise.register_noise_model("wide", params=("sigma0",), positive=("max_range",))(linear)
    with pytest.raises(ValueError, match=r"'narrow': compiled with .*; allowed: "):
        noise.register_noise_model("narrow", params=())(numba.cfunc("float64(float64)")(
            lambda d: d))
    assert "wide" not in noise.names() and "narrow" not in noise.names()


def test_an_episode_runs_with_the_model_and_its_readings_follow_it(
        linear_model: noise.NoiseModel) -> None:
    env = iknap_env.parallel_env(n_robots=3, n_humans=6, max_time_s=6.0, noise_model=NAME,
                                 noise_alpha=0.25, **{"sensors.max_range": float("inf")})
    env.reset(seed=3)
    sim, up = env.unwrapped.sim, env.unwrapped.uplink()
    d = np.linalg.norm(sim.world.human_pos[None] - sim.world.robot_pos[:, None], axis=-1)
    assert up.fresh.sum() >= 2  # what the robots see at t = 0, with its sigma
    np.testing.assert_allclose(up.obs_sigma[..., 0][up.fresh], (0.02 + 0.25 * d)[up.fresh],
                               rtol=1e-12)
    np.testing.assert_allclose(up.obs_sigma[..., 1][up.fresh], (0.04 + 0.5 * d)[up.fresh],
                               rtol=1e-12)
    quadratic = 0.02 + 0.25 * d * d
    assert not np.allclose(up.obs_sigma[..., 0][up.fresh], quadratic[up.fresh])
    done = False
    while not done:
        _, _, term, trunc, infos = env.step({a: np.zeros(env.action_space(a).shape, np.int8)
                                             for a in env.agents})
        done = all(term.values()) or all(trunc.values())
    assert np.isfinite(infos[env.possible_agents[0]]["episode"]["belief_rmse"])
