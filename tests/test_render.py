"""Rendering: rgb_array frames, the AEC render test, human mode headless, GIF helper."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pygame")

from pettingzoo.test import render_test  # noqa: E402

import iknap_env  # noqa: E402
from iknap_bench import record_episode  # noqa: E402
from iknap_env.render import LEGEND_HEIGHT, Renderer, save_episode_gif  # noqa: E402

SMALL = dict(n_robots=3, n_humans=4, max_time_s=20.0)


def test_rgb_array_shape_dtype_and_changes() -> None:
    env = iknap_env.parallel_env(render_mode="rgb_array", **SMALL)
    env.reset(seed=0)
    f0 = env.render()
    assert isinstance(f0, np.ndarray) and f0.dtype == np.uint8
    assert f0.shape == (400 + LEGEND_HEIGHT, 600, 3)  # 30 m x 20 m at 20 px/m, the legend
    for _ in range(5):
        env.step({a: np.ones(env.n_slots, np.int8) for a in env.agents})
    f1 = env.render()
    assert f1.shape == f0.shape
    assert np.count_nonzero(np.any(f1 != f0, axis=2)) > 50
    assert len(np.unique(f1.reshape(-1, 3), axis=0)) > 5  # not a blank canvas
    env.close()


def test_render_without_mode_returns_none() -> None:
    env = iknap_env.parallel_env(**SMALL)
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


def test_pettingzoo_render_test_aec(monkeypatch) -> None:
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # the test also opens "human" mode
    render_test(lambda render_mode=None: iknap_env.env(render_mode=render_mode, **SMALL))


def test_messages_and_beliefs_are_drawn() -> None:
    env = iknap_env.parallel_env(bandwidth=float("inf"), **SMALL)
    env.reset(seed=1)
    sim = env.unwrapped.sim
    while env.agents and not (env.unwrapped.last_cycle or {}).get("delivered"):
        env.step({a: np.ones(env.n_slots, np.int8) for a in env.agents})
    rend = Renderer(env.unwrapped.config, belief_robot=None, sight_lines=False)
    plain = rend.rgb_array(sim, delivered=False)
    arcs = rend.rgb_array(sim, delivered=True)
    assert not np.array_equal(plain, arcs)
    ell = Renderer(env.unwrapped.config, belief_robot="all", sight_lines=False)
    assert not np.array_equal(plain, ell.rgb_array(sim, delivered=False))


def test_recorded_episode_and_gif(tmp_path) -> None:
    import imageio.v2 as imageio

    frames = record_episode(SMALL, None, seed=0, max_cycles=6)
    assert len(frames) == 7 and frames[0].shape == (400 + LEGEND_HEIGHT, 600, 3)
    path = save_episode_gif(frames, tmp_path / "ep.gif", fps=5)
    back = imageio.mimread(path)
    assert len(back) >= 2 and back[0].shape[:2] == (400 + LEGEND_HEIGHT, 600)

    class AllFresh:  # a selector: every fresh observation to everyone
        def reset(self, seed=None) -> None:
            self.calls = 0

        def select(self, uplink):
            self.calls += 1
            return np.broadcast_to(uplink.fresh[:, None, :], (uplink.n, uplink.n, uplink.m))

    sel = AllFresh()
    sent = record_episode(SMALL, sel, seed=1, max_cycles=4)
    assert sel.calls == 4 and len(sent) == 5
    assert len(imageio.mimread(save_episode_gif(sent, tmp_path / "sel.gif"))) >= 2
    with pytest.raises(ValueError, match="fps"):
        save_episode_gif(frames, tmp_path / "bad.gif", fps=0)
    with pytest.raises(ValueError, match="record_episode"):
        save_episode_gif(iknap_env.parallel_env(**SMALL), tmp_path / "env.gif")


def test_recorded_frames_are_the_envs_frames() -> None:
    """The benchmark loop draws the same episode the env renders, cycle by cycle."""
    env = iknap_env.parallel_env(**SMALL, render_mode="rgb_array")
    env.reset(seed=3)
    expected = [env.render()]
    for _ in range(3):
        env.step({})
        expected.append(env.render())
    frames = record_episode(SMALL, "none", seed=3, max_cycles=3)
    assert len(frames) == 4
    for got, want in zip(frames, expected, strict=True):
        np.testing.assert_array_equal(got, want)


def test_legend_strip_and_no_legend() -> None:
    env = iknap_env.parallel_env(**SMALL)
    env.reset(seed=0)
    sim = env.unwrapped.sim
    with_legend = Renderer(env.unwrapped.config).rgb_array(sim)
    bare = Renderer(env.unwrapped.config, legend=False).rgb_array(sim)
    assert bare.shape == (400, 600, 3)
    assert np.array_equal(with_legend[:400], bare)  # the legend never covers the map
    strip = with_legend[400:]
    assert len(np.unique(strip.reshape(-1, 3), axis=0)) > 5  # marks and labels drawn


def test_uncertain_beliefs_are_capped() -> None:
    """A stale belief (2-sigma radius far beyond the cap) draws only within the cap radius."""
    import math

    env = iknap_env.parallel_env(**SMALL)
    env.reset(seed=0)
    for _ in range(60):  # beliefs age without messages
        env.step({})
    sim = env.unwrapped.sim
    cfg = env.unwrapped.config
    base = Renderer(cfg, belief_robot=None, sight_lines=False, legend=False)
    plain = base.rgb_array(sim)
    cap = 1.0
    for robot in range(sim.n):
        beliefs = np.nonzero(sim.beliefs.has[robot])[0]
        wide = [j for j in beliefs
                if 2 * math.sqrt(np.linalg.eigvalsh(sim.beliefs.cov[robot, j, :2, :2]).max())
                > 3 * cap]
        if wide:
            break
    assert wide, "no stale belief to draw"
    rend = Renderer(cfg, belief_robot=robot, sight_lines=False, legend=False, belief_cap_m=cap)
    changed = np.any(rend.rgb_array(sim) != plain, axis=2)
    assert changed.any()
    ys, xs = np.nonzero(changed)
    pts = np.stack([xs / 20.0, (400 - ys) / 20.0], axis=1)  # pixels -> metres
    means = sim.beliefs.mean[robot, beliefs, :2]
    near = np.min(np.linalg.norm(pts[:, None] - means[None], axis=2), axis=1)
    big = [2 * math.sqrt(np.linalg.eigvalsh(sim.beliefs.cov[robot, j, :2, :2]).max())
           for j in beliefs]
    assert near.max() <= max(min(r, cap) for r in big) + 0.2
    for j in wide:  # each stale belief is still shown: a circle of the cap radius at its mean
        d = np.linalg.norm(pts - sim.beliefs.mean[robot, j, :2], axis=1)
        assert np.any(np.abs(d - cap) < 0.15), j
    with pytest.raises(ValueError, match="belief_cap_m"):
        Renderer(cfg, belief_cap_m=0)


def test_missing_pygame_names_the_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "pygame", None)
    with pytest.raises(ImportError, match=r"pygame-ce: pip install -e \"\.\[render\]\""):
        iknap_env.parallel_env(render_mode="rgb_array", **SMALL)
    iknap_env.parallel_env(**SMALL).reset(seed=0)  # no render mode: no pygame needed
