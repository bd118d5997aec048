"""Tests for iknap_env.perception.sensors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pymunk
import pytest

from iknap_env.config import EnvConfig
from iknap_env.perception import noise as noise_models
from iknap_env.perception.sensors import (
    Observation,
    SensorParams,
    mutual_occlusion,
    noise_sigma,
    observe,
    segment_blocked,
    visibility,
    visible_points,
)


def sensor_params(**changes: object) -> SensorParams:
    """The config's sensor parameters (``SensorParams.from_config``, the one mapping), with an
    unlimited range unless given, and ``changes``."""
    return dataclasses.replace(SensorParams.from_config(EnvConfig()),
                               **{"max_range": np.inf, **changes})

BOX = np.array([[4.0, -1.0, 6.0, 1.0]])  # shelf between x=4 and x=6, y in [-1, 1]


# ---------------------------------------------------------------------------
# geometry
# ---------------------------------------------------------------------------


def test_staged_occlusion_and_plain_view() -> None:
    robot = np.array([[0.0, 0.0]])
    humans = np.array([[10.0, 0.0], [10.0, 5.0], [3.0, 0.0]])  # behind, plain view, in front
    vis = visibility(robot, humans, BOX)
    assert vis.shape == (1, 3)
    assert vis.dtype == np.bool_
    assert vis.tolist() == [[False, True, True]]
    assert segment_blocked(0.0, 0.0, 10.0, 0.0, BOX)
    assert not segment_blocked(0.0, 0.0, 10.0, 5.0, BOX)


def test_boundary_conventions() -> None:
    # grazing the top edge y=1 counts as blocked
    assert segment_blocked(0.0, 1.0, 10.0, 1.0, BOX)
    # touching only the corner (4, 1) counts as blocked
    assert segment_blocked(3.0, 0.0, 5.0, 2.0, BOX)
    # just above it is not
    assert not segment_blocked(0.0, 1.0 + 1e-9, 10.0, 1.0 + 1e-9, BOX)
    # endpoint exactly on the boundary, rest outside: not blocked
    assert not segment_blocked(0.0, 0.0, 4.0, 0.0, BOX)
    # endpoint strictly inside: blocked
    assert segment_blocked(0.0, 0.0, 5.0, 0.0, BOX)
    # vertical segment (dx == 0) through the box and beside it
    assert segment_blocked(5.0, -5.0, 5.0, 5.0, BOX)
    assert not segment_blocked(7.0, -5.0, 7.0, 5.0, BOX)
    # zero-length segments
    assert not segment_blocked(0.0, 0.0, 0.0, 0.0, BOX)
    assert segment_blocked(5.0, 0.0, 5.0, 0.0, BOX)
    # no boxes at all
    empty = np.zeros((0, 4))
    assert not segment_blocked(0.0, 0.0, 10.0, 0.0, empty)
    assert visibility(np.zeros((2, 2)), np.ones((3, 2)), empty).all()


def test_max_range() -> None:
    robot = np.array([[0.0, 0.0]])
    humans = np.array([[0.0, 2.9], [0.0, 3.1], [-3.0, 0.0]])
    assert visibility(robot, humans, BOX, max_range=3.0).tolist() == [[True, False, True]]
    assert visibility(robot, humans, BOX).all()
    assert visible_points(np.array([0.0, 0.0]), humans, BOX, max_range=3.0).tolist() == [
        True, False, True,
    ]


def test_visible_points_matches_visibility() -> None:
    rng = np.random.default_rng(3)
    boxes = _random_boxes(rng, 6)
    pts = rng.uniform(0, 20, size=(50, 2))
    origin = np.array([1.0, 1.0])
    expected = visibility(origin[None], pts, boxes)[0]
    assert np.array_equal(visible_points(origin, pts, boxes), expected)
    assert expected.any() and not expected.all()


def test_mutual_occlusion() -> None:
    pts = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 5.0], [10.0, 5.0]])
    occ = mutual_occlusion(pts, BOX)
    assert occ.shape == (4, 4)
    assert np.array_equal(occ, occ.T)
    assert not occ.diagonal().any()
    assert occ[0, 1] and occ[1, 0]
    assert not occ[0, 2] and not occ[2, 3]
    # consistent with visibility off the diagonal
    vis = visibility(pts, pts, BOX)
    off = ~np.eye(4, dtype=bool)
    assert np.array_equal(occ[off], ~vis[off])


def _random_boxes(rng: np.random.Generator, k: int) -> np.ndarray:
    lo = rng.uniform(0.0, 18.0, size=(k, 2))
    size = rng.uniform(0.3, 4.0, size=(k, 2))
    return np.concatenate([lo, lo + size], axis=1)


def _inside_any(p: np.ndarray, boxes: np.ndarray) -> bool:
    return bool(
        np.any(
            (p[0] >= boxes[:, 0]) & (p[0] <= boxes[:, 2]) & (p[1] >= boxes[:, 1])
            & (p[1] <= boxes[:, 3])
        )
    )


def test_matches_pymunk_on_random_scenes() -> None:
    rng = np.random.default_rng(12345)
    n_checked = 0
    n_blocked = 0
    for _scene in range(20):
        boxes = _random_boxes(rng, int(rng.integers(1, 12)))
        space = pymunk.Space()
        for xmin, ymin, xmax, ymax in boxes:
            verts = [(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)]
            space.add(pymunk.Poly(space.static_body, verts))
        segs = []
        while len(segs) < 200:
            p0 = rng.uniform(-1.0, 23.0, size=2)
            p1 = rng.uniform(-1.0, 23.0, size=2)
            if _inside_any(p0, boxes) or _inside_any(p1, boxes):
                continue
            segs.append((p0, p1))
        p0s = np.array([s[0] for s in segs])
        p1s = np.array([s[1] for s in segs])
        vis = visibility(p0s, p1s, boxes)
        for i, (p0, p1) in enumerate(segs):
            ref = space.segment_query_first(tuple(p0), tuple(p1), 0, pymunk.ShapeFilter())
            ref_blocked = ref is not None
            ours = segment_blocked(p0[0], p0[1], p1[0], p1[1], boxes)
            assert ours == ref_blocked, (p0, p1, boxes)
            assert vis[i, i] == (not ref_blocked)
            n_checked += 1
            n_blocked += ref_blocked
    assert n_checked == 4000
    # the scenes must exercise both outcomes substantially
    assert 0.2 * n_checked < n_blocked < 0.9 * n_checked


# ---------------------------------------------------------------------------
# noise model
# ---------------------------------------------------------------------------


def test_noise_sigma_models() -> None:
    d = np.array([0.0, 0.25, 1.0, 2.0, 10.0])
    q = noise_sigma(d, "quadratic", (0.02, 0.01))
    assert q.tolist() == (0.02 + 0.01 * d * d).tolist()
    assert np.all(np.diff(q) > 0)  # accuracy falls with distance
    p = noise_sigma(d, "paper", (0.01, 0.5))
    assert p.tolist() == (0.01 / np.maximum(d, 0.5) ** 2).tolist()
    assert p[0] == p[1] == pytest.approx(0.04)  # clamped below d_min
    assert np.all(np.diff(p[1:]) < 0)  # the literal formula improves with distance
    assert noise_sigma(d.reshape(5, 1)).shape == (5, 1)
    assert noise_sigma(d).tolist() == noise_sigma(d, "quadratic", (0.02, 0.02)).tolist()


def test_noise_sigma_unknown_model_or_too_many_coefficients() -> None:
    with pytest.raises(ValueError, match=r"'cubic'.*quadratic.*paper"):
        noise_sigma(np.ones(3), "cubic", (0.02, 0.01))
    with pytest.raises(ValueError, match=r"'paper' reads 2 coefficients"):
        noise_sigma(np.ones(3), "paper", (0.02, 0.01, 0.5))
    with pytest.raises(ValueError, match="cubic"):
        sensor_params(model="cubic")
    with pytest.raises(ValueError, match="coef must hold 4 numbers"):
        sensor_params(coef=(0.02, 0.01))


@pytest.mark.parametrize("model", ["quadratic", "paper"])
def test_the_kernel_and_noise_sigma_share_the_model(model: str) -> None:
    """The observation's true sigma is exactly the registered model's sigma at each
    distance: one definition serves the kernel and the array function."""
    cfg = EnvConfig().replace(noise_model=model, noise_alpha=0.3)
    params = dataclasses.replace(SensorParams.from_config(cfg), max_range=np.inf)
    robots = np.array([[0.0, 0.0], [1.0, 2.0]])
    humans = np.array([[0.2, 0.1], [3.0, 0.0], [7.5, -4.0]])
    obs = observe(robots, humans, np.zeros_like(humans), np.zeros((0, 4)), params,
                  np.random.default_rng(1))
    d = np.linalg.norm(humans[None] - robots[:, None], axis=-1)
    n_coef = len(noise_models.get(model).params)
    expected = noise_sigma(d, model, params.coef[:n_coef])
    assert obs.visible.all()
    assert obs.true_sigma[..., 0].tolist() == expected.tolist()
    assert obs.true_sigma[..., 1].tolist() == (2.0 * expected).tolist()


def test_sigma0_and_the_models_positive_fields_have_one_rule() -> None:
    """sigma0 > 0 is the config's rule; the paper model adds noise_alpha > 0 (its
    ``positive`` fields); SensorParams checks neither again."""
    with pytest.raises(ValueError, match=r"'sensors.sigma0' = 0.0 is out of range"):
        EnvConfig().replace(**{"sensors.sigma0": 0.0})
    with pytest.raises(ValueError, match=r"'sensors.noise_alpha' = 0.0 .*> 0 with "
                                         r"noise_model = 'paper'"):
        EnvConfig().replace(noise_model="paper", noise_alpha=0.0)
    assert EnvConfig().replace(noise_alpha=0.0).sensors.noise_alpha == 0.0  # quadratic: σ0
    assert noise_models.get("paper").positive == ("noise_alpha",)
    assert noise_models.get("quadratic").positive == ()


# ---------------------------------------------------------------------------
# observe
# ---------------------------------------------------------------------------


def _scene() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    robots = np.array([[0.0, 0.0], [0.0, 6.0]])
    humans = np.array([[10.0, 0.0], [3.0, 3.0], [8.0, 6.0]])
    vel = np.array([[1.0, 0.0], [0.0, -0.5], [0.3, 0.3]])
    return robots, humans, vel


def test_observe_shapes_and_masking() -> None:
    robots, humans, vel = _scene()
    params = sensor_params(coef=(0.05, 0.01, 0.0, 0.0), vel_sigma_ratio=2.0)
    obs = observe(robots, humans, vel, BOX, params, np.random.default_rng(0))
    assert isinstance(obs, Observation)
    assert obs.visible.shape == (2, 3)
    assert obs.mean.shape == (2, 3, 4)
    assert obs.sigma.shape == obs.true_sigma.shape == (2, 3, 2)
    assert not obs.visible[0, 0] and obs.visible[0, 1] and obs.visible[1, 2]
    hidden = ~obs.visible
    assert np.all(obs.mean[hidden] == 0) and np.all(obs.sigma[hidden] == 0)
    assert np.all(obs.true_sigma[hidden] == 0)
    d = np.linalg.norm(humans[None] - robots[:, None], axis=-1)
    exp = 0.05 + 0.01 * d**2
    np.testing.assert_allclose(obs.true_sigma[..., 0][obs.visible], exp[obs.visible])
    np.testing.assert_allclose(obs.true_sigma[..., 1], 2.0 * obs.true_sigma[..., 0])


def test_observe_empirical_std_matches_true_sigma() -> None:
    robots = np.array([[0.0, 0.0]])
    humans = np.array([[3.0, 0.0], [0.0, 8.0]])
    vel = np.array([[1.0, -1.0], [0.5, 0.2]])
    params = sensor_params(coef=(0.02, 0.01, 0.0, 0.0), vel_sigma_ratio=1.5)
    rng = np.random.default_rng(7)
    draws = np.stack(
        [observe(robots, humans, vel, np.zeros((0, 4)), params, rng).mean for _ in range(20000)]
    )
    obs0 = observe(robots, humans, vel, np.zeros((0, 4)), params, rng)
    truth = np.concatenate([humans, vel], axis=1)[None]  # [1, m, 4]
    err = draws - truth[None]
    std = err.std(axis=0)  # [1, m, 4]
    ts = obs0.true_sigma
    expected = np.concatenate([ts[..., :1], ts[..., :1], ts[..., 1:], ts[..., 1:]], axis=-1)
    np.testing.assert_allclose(std, expected, rtol=0.05)
    np.testing.assert_allclose(err.mean(axis=0), 0.0, atol=0.05 * expected.max())


def test_perceived_factor_scales_sigma_only() -> None:
    robots, humans, vel = _scene()
    a = observe(robots, humans, vel, BOX, sensor_params(), np.random.default_rng(5))
    b = observe(
        robots, humans, vel, BOX, sensor_params(perceived_factor=0.25), np.random.default_rng(5)
    )
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.true_sigma, b.true_sigma)
    np.testing.assert_array_equal(a.visible, b.visible)
    np.testing.assert_allclose(b.sigma, 0.25 * a.true_sigma)
    np.testing.assert_allclose(a.sigma, a.true_sigma)
    assert np.any(b.sigma != a.sigma)


def test_observe_deterministic_with_seed() -> None:
    robots, humans, vel = _scene()
    p = sensor_params()
    a = observe(robots, humans, vel, BOX, p, np.random.default_rng(42))
    b = observe(robots, humans, vel, BOX, p, np.random.default_rng(42))
    c = observe(robots, humans, vel, BOX, p, np.random.default_rng(43))
    np.testing.assert_array_equal(a.mean, b.mean)
    assert not np.array_equal(a.mean[a.visible], c.mean[c.visible])


def test_rng_draw_count_independent_of_visibility() -> None:
    robots, humans, vel = _scene()
    p = sensor_params()
    rng_a = np.random.default_rng(9)
    rng_b = np.random.default_rng(9)
    none_blocked = observe(robots, humans, vel, np.zeros((0, 4)), p, rng_a)
    wall = np.array([[-100.0, -100.0, 100.0, 100.0]])  # everything occluded
    all_blocked = observe(robots + 200.0, humans, vel, wall, p, rng_b)
    assert none_blocked.visible.all() and not all_blocked.visible.any()
    assert rng_a.bit_generator.state == rng_b.bit_generator.state
    assert rng_a.random() == rng_b.random()


def _segment_blocked_plain(p0x, p0y, p1x, p1y, boxes) -> bool:
    """The slab test over every box, without the bounding-box prefilter (a reference)."""
    from iknap_env.perception.sensors import _segment_hits_box

    dx, dy = p1x - p0x, p1y - p0y
    return any(_segment_hits_box(p0x, p0y, dx, dy, *boxes[k]) for k in range(len(boxes)))


def test_segment_prefilter_gives_the_plain_answer() -> None:
    """Random segments against boxes on a 0.5 m grid, with end points on box edges and
    corners and axis-parallel segments (the boundary cases of the closed-box convention)."""
    from iknap_env.perception.sensors import segment_blocked

    rng = np.random.default_rng(7)
    grid = np.arange(0.0, 10.5, 0.5)
    for _ in range(3000):
        k = rng.integers(1, 6)
        x0, y0 = rng.choice(grid, (2, k))
        boxes = np.column_stack([x0, y0, x0 + rng.integers(0, 4, k) * 0.5,
                                 y0 + rng.integers(0, 4, k) * 0.5]).astype(np.float64)
        pts = [rng.choice(grid) if rng.random() < 0.5 else rng.uniform(-1.0, 11.0)
               for _ in range(4)]
        if rng.random() < 0.2:
            pts[3] = pts[1]  # horizontal
        got = segment_blocked(*pts, boxes)
        assert got == _segment_blocked_plain(*pts, boxes), (pts, boxes)
