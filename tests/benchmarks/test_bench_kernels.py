"""bench_kernels: the control-tick replay measures the same work every time, and says so."""

import pytest

from iknap_bench import bench_kernels


def test_replay_repeats_the_same_ticks_from_the_captured_states() -> None:
    states = bench_kernels.capture(episodes=1, captures=6, seed=3)
    assert len(states) == 6
    _, rows_a = bench_kernels.replay(states, repeats=1)
    _, rows_b = bench_kernels.replay(states, repeats=2)
    assert rows_a == rows_b  # deep copies: a replay never sees another's geodesic rows
    # the captured states are not consumed by a replay
    _, rows_c = bench_kernels.replay(states, repeats=1)
    assert rows_c == rows_a
    # with the blind-spot rule off no geodesic row is ever computed
    _, rows_off = bench_kernels.replay(states, 1, {"corner_lookahead": 0.0})
    assert rows_off == 0.0


def test_main_prints_every_figure(capsys) -> None:
    bench_kernels.main(["--episodes", "1", "--captures", "4", "--repeats", "1"])
    out = capsys.readouterr().out
    assert "control_tick on 4 captured" in out
    for label in bench_kernels.KNOCKOUTS:
        assert label in out
    assert "us per row" in out
    assert "crossing into numba" in out


def test_dispatch_times_every_hot_kernel_with_the_arguments_it_was_given() -> None:
    costs = bench_kernels.dispatch_us(seed=1, repeats=1, calls=10)
    assert set(costs) == {name for _, name in bench_kernels.DISPATCH_KERNELS}
    for us, arrays, _ in costs.values():
        assert us > 0 and arrays > 0
    # the control tick's groups: 11 arguments holding every array and parameter it reads
    _, arrays, scalars = costs["_control_tick_fields"]
    assert arrays >= 30 and scalars >= 50
    # the kernels are put back: the env runs its own kernels again
    from iknap_env.nav import control

    assert type(control._control_tick_fields).__name__ == "CPUDispatcher"


def test_bad_counts_are_rejected_with_the_flag_and_value(capsys) -> None:
    with pytest.raises(SystemExit):
        bench_kernels.main(["--repeats", "0"])
    assert "--repeats = 0 is not allowed" in capsys.readouterr().err
