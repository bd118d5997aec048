"""The trainer's compute options: numpy's tanh (equal to torch's to 1 ulp, torch's gradient),
swapped into the networks without touching their weights; a run with it (and its envs in
worker processes) is deterministic; ``--fast`` is the FAST preset with FAST_N_EPOCHS, each of
its flags overridable."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from iknap_policies.learned import train as trainer  # noqa: E402
from iknap_policies.learned.train import (  # noqa: E402
    FAST,
    FAST_N_EPOCHS,
    BCConfig,
    Compute,
    EvalConfig,
    NumpyTanh,
    PPOHyper,
    train,
    use_numpy_tanh,
)

TINY = {"n_robots": 3, "n_humans": 3, "max_time_s": 6, "bandwidth": 3.0}
HYPER = PPOHyper(n_steps=16, batch_size=48, n_epochs=2, hidden=(16,), critic_hidden=(16,))


def test_numpy_tanh_is_torch_tanh_to_one_ulp_with_torch_gradient() -> None:
    gen = torch.Generator().manual_seed(0)
    x = (torch.randn(4000, 9, generator=gen) * 3).requires_grad_(True)
    want = torch.tanh(x)
    got = NumpyTanh()(x)
    np.testing.assert_array_max_ulp(got.detach().numpy(), want.detach().numpy(), maxulp=1)
    g = torch.randn(4000, 9, generator=gen)
    (grad,) = torch.autograd.grad(got, x, g)
    np.testing.assert_allclose(grad.numpy(), (g * (1 - got.detach() ** 2)).numpy(), rtol=1e-6,
                               atol=1e-7)  # d tanh = 1 - y² of its own y
    (want_grad,) = torch.autograd.grad(want, x, g)
    np.testing.assert_allclose(grad.numpy(), want_grad.numpy(), rtol=1e-5, atol=1e-6)
    with torch.no_grad():  # the rollouts' forward passes, on a strided view
        view = x.detach()[:, ::2]
        np.testing.assert_array_max_ulp(NumpyTanh()(view).numpy(), torch.tanh(view).numpy(),
                                        maxulp=1)


def test_use_numpy_tanh_swaps_every_tanh_and_keeps_the_weights() -> None:
    net = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.Tanh(),
                              torch.nn.Sequential(torch.nn.Linear(4, 4), torch.nn.Tanh()),
                              torch.nn.ReLU(), torch.nn.Linear(4, 1))
    before = {k: v.clone() for k, v in net.state_dict().items()}
    x = torch.randn(50, 3)
    want = net(x).detach()
    assert use_numpy_tanh(net) == 2
    assert not any(isinstance(m, torch.nn.Tanh) for m in net.modules())
    assert sum(isinstance(m, NumpyTanh) for m in net.modules()) == 2
    assert isinstance(net[3], torch.nn.ReLU)
    after = net.state_dict()
    assert after.keys() == before.keys()
    assert all(torch.equal(after[k], before[k]) for k in before)
    np.testing.assert_allclose(net(x).detach().numpy(), want.numpy(), rtol=1e-5, atol=1e-6)


@pytest.mark.statistical
def test_a_fast_run_is_deterministic_and_records_its_compute(tmp_path: Path) -> None:
    """numpy's tanh and two worker processes: the same seed gives the same parameters, and
    config.json records the compute settings (they change the run)."""
    fast = Compute(n_parallel=2, workers=2, threads=1, tanh="numpy")
    kw = {"hyper": HYPER, "bc": BCConfig(episodes=1, stride=1, epochs=2),
          "evaluation": EvalConfig(every=0, seeds=0), "progress": False}
    recs = [train("ppo_knapsack", 192, tmp_path / name, TINY, seed=5, compute=c, **kw)
            for name, c in (("a", fast), ("b", fast), ("torch", Compute(n_parallel=2,
                                                                         workers=2)))]
    assert recs[0]["compute"] == {"n_parallel": 2, "workers": 2, "threads": 1, "tanh": "numpy"}
    with np.load(tmp_path / "a" / "weights.npz") as a, \
            np.load(tmp_path / "b" / "weights.npz") as b, \
            np.load(tmp_path / "torch" / "weights.npz") as t:
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k])
            np.testing.assert_allclose(a[k], t[k], rtol=0, atol=1e-3)  # 1 ulp, few updates


def test_a_bad_tanh_kernel_is_named(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"tanh must be one of \['torch', 'numpy'\], got 'c'"):
        train("ppo", 0, tmp_path, TINY, compute=Compute(tanh="c"), progress=False)


@pytest.fixture()
def calls(monkeypatch):
    seen: list[dict] = []
    monkeypatch.setattr(trainer, "train", lambda *a, **kw: seen.append(kw) or {})
    return seen


def test_fast_is_the_preset_and_its_flags_override_it(calls, tmp_path) -> None:
    base = ["--method", "ppo", "--timesteps", "0", "--out", str(tmp_path), "--quiet"]
    assert trainer.main(base) == 0
    assert trainer.main([*base, "--fast"]) == 0
    assert trainer.main([*base, "--fast", "--n-parallel", "2", "--tanh", "torch",
                         "--n-epochs", "3"]) == 0
    assert trainer.main([*base, "--tanh", "numpy"]) == 0
    assert [kw["compute"] for kw in calls] == [
        Compute(), FAST, Compute(n_parallel=2, workers=FAST.workers, threads=FAST.threads),
        Compute(tanh="numpy")]
    assert [kw["hyper"].n_epochs for kw in calls] == [PPOHyper.n_epochs, FAST_N_EPOCHS, 3,
                                                      PPOHyper.n_epochs]
    assert FAST.tanh == "numpy" and FAST_N_EPOCHS < PPOHyper.n_epochs
    assert FAST.workers == 0 or FAST.n_parallel % FAST.workers == 0
