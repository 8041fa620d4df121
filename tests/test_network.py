"""The NetworkChannel: known answers of its delay, jitter and loss models, through the model and through FMPy."""
import json
import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from components.delay import DelayBuffer
from components.network import ChannelConfig, NetworkChannel, parse_trace
from helpers import PAPER, SCENARIOS
from hsi_cosim import scenario
from hsi_cosim.studies.run import simulate

H = 0.005


def run_model(config: ChannelConfig, u, steps: int, h: float = H, width: int = 1):
    """(y, age) after each step of the model fed with u(t)."""
    ch = NetworkChannel(config, width)
    ch.reset(0.0, np.atleast_1d(u(0.0)))
    out, ys, ages = np.zeros(width), [], []
    for k in range(steps):
        ch.step(k * h, h, np.atleast_1d(u(k * h)), out)
        ys.append(out.copy())
        ages.append(ch.age((k + 1) * h))
    return np.array(ys), np.array(ages), ch


@pytest.mark.parametrize("T", [0.0, 0.3, 0.3013])  # a multiple of the step, and not (interpolated)
def test_constant_delay_is_the_delay_line_bit_for_bit(T):
    def u(t):
        return np.array([math.sin(t), math.cos(3 * t)])

    ys, ages, ch = run_model(ChannelConfig(T=T), u, 800, width=2)
    buf, ref = DelayBuffer(T, 2), np.zeros(2)
    buf.reset(0.0, u(0.0))
    for k in range(800):
        buf.push(k * H, u(k * H))
        buf.value(k * H + H - T, out=ref)
        buf.prune()
        assert np.array_equal(ys[k], ref)
    assert np.allclose(ages, T) and ch.out_of_order == 0


def test_sinusoidal_delay_against_the_analytically_delayed_signal():
    T, A, f = 0.4, 0.2, 0.5  # dT/dt <= 2 pi A f = 0.63 < 1: nothing overtakes

    def u(t):
        return math.sin(2.0 * t)

    ys, ages, ch = run_model(ChannelConfig(T=T, delay_model="sinusoid", A=A, f=f), u, 4000)
    t = (np.arange(4000) + 1) * H
    delay = T + A * np.sin(2 * np.pi * f * t)
    exact = np.sin(2.0 * np.maximum(t - delay, 0.0))
    # linear interpolation between samples h apart: error <= h^2 / 8 max|u''| = h^2 / 8 * 4
    assert np.max(np.abs(ys[:, 0] - exact)) <= H * H / 8 * 4 * (1 + 1e-6)
    assert np.allclose(ages, delay, atol=1e-12) and ch.out_of_order == 0


def test_a_delay_faster_than_time_holds_in_order_and_reads_back_when_reordering():
    config = dict(T=0.4, delay_model="sinusoid", A=0.4, f=1.0)  # dT/dt up to 2.5
    ramp = float
    ys, _, ch = run_model(ChannelConfig(**config), ramp, 1000)
    assert ch.out_of_order > 0 and np.all(np.diff(ys[:, 0]) >= 0.0)  # the time read never goes back
    ys_r, _, ch_r = run_model(ChannelConfig(**config, order="reorder"), ramp, 1000)
    assert ch_r.out_of_order == 0 and np.any(np.diff(ys_r[:, 0]) < 0.0)


def test_random_walk_stays_within_its_bounds_and_trace_interpolates():
    _, ages, _ = run_model(ChannelConfig(T=0.5, delay_model="random_walk", sigma=0.2, T_min=0.3, T_max=0.8), float,
                           20000)
    assert ages.min() >= 0.3 - 1e-12 and ages.max() <= 0.8 + 1e-12 and ages.std() > 0.05
    trace = parse_trace("0: 0.1; 10: 0.5; 20: 0.5")
    _, ages, _ = run_model(ChannelConfig(delay_model="trace", trace=trace), float, 4000)
    t = (np.arange(4000) + 1) * H
    assert np.allclose(ages, np.interp(t, [0, 10, 20], [0.1, 0.5, 0.5]), atol=1e-12)


@pytest.mark.parametrize("order", ["in-order", "reorder"])
def test_packets_with_jitter_the_receiver_holds_the_newest(order):
    config = ChannelConfig(T=0.1, jitter="uniform", jitter_scale=0.05, order=order, seed=2)
    ys, ages, ch = run_model(config, float, 4000)  # u(t) = t: the value held is its send time
    t = (np.arange(4000) + 1) * H
    assert np.all(np.diff(ys[:, 0]) >= 0.0)  # never an older packet after a newer one
    assert np.allclose(ages, t - ys[:, 0], atol=1e-12)
    assert ages[100:].min() >= 0.1 - 1e-12 and ages.max() <= 0.15 + H + 1e-12
    if order == "reorder":
        assert ch.out_of_order > 100  # overtaken packets arrive late and are dropped
    else:
        assert ch.out_of_order == 0


def test_bernoulli_and_gilbert_elliott_loss_against_their_stationary_values():
    n = 200_000
    _, _, ch = run_model(ChannelConfig(T=0.0, loss="bernoulli", p_loss=0.1, seed=4), float, n)
    sd = math.sqrt(0.1 * 0.9 / n)
    assert abs(ch.lost / n - 0.1) < 4 * sd  # 4 standard deviations: a false alarm 1 in 16000

    p_gb, p_bg = 0.02, 0.25  # the classic Gilbert channel: every packet lost in the bad state, none in the good
    cfg = ChannelConfig(T=0.0, loss="gilbert-elliott", p_gb=p_gb, p_bg=p_bg, loss_good=0.0, loss_bad=1.0, seed=7)
    ch = NetworkChannel(cfg, 1)
    ch.reset(0.0, np.zeros(1))
    out, lost = np.zeros(1), np.zeros(n, bool)
    for k in range(n):
        before = ch.lost
        ch.step(k * H, H, np.zeros(1), out)
        lost[k] = ch.lost > before
    pi_bad = p_gb / (p_gb + p_bg)
    rho = 1.0 - p_gb - p_bg  # the loss indicator's lag-1 correlation: the mean's variance grows by (1+rho)/(1-rho)
    assert abs(lost.mean() - pi_bad) < 4 * math.sqrt(pi_bad * (1 - pi_bad) / n * (1 + rho) / (1 - rho))
    edges = np.flatnonzero(np.diff(np.concatenate([[0], lost.astype(int), [0]])))
    bursts = edges[1::2] - edges[::2]
    # burst lengths are geometric with mean 1/p_bg and variance (1 - p_bg)/p_bg^2
    assert abs(bursts.mean() - 1 / p_bg) < 4 * math.sqrt((1 - p_bg) / p_bg ** 2 / bursts.size)
    assert ch.burst_max == bursts.max()


@pytest.mark.parametrize("bad, message", [
    (dict(delay_model="sinusoid", T=0.1, A=0.2), "A: |A| must not exceed T"),
    (dict(delay_model="random_walk", T=0.5, T_min=0.6, T_max=0.8), "T_min, T_max"),
    (dict(loss="bernoulli", p_loss=1.5), "p_loss: a probability"),
    (dict(jitter="gaussian"), "jitter: must be one of"),
])
def test_nonsense_channel_parameters_are_refused(bad, message):
    with pytest.raises(ValueError, match=message.replace("|", r"\|")):
        NetworkChannel(ChannelConfig(**bad), 1)


# ---- through FMPy ---------------------------------------------------------------------------
def channel_outputs(slave, steps: int, **parameters) -> np.ndarray:
    s = slave("NetworkChannel").init(**parameters)
    rows = []
    for k in range(steps):
        s.set(u=np.full(6, k * 0.01))
        s.step(0.01)
        rows.append(np.concatenate([s.get("y"), s.get("age"), s.get("lost"), s.get("out_of_order")]))
    return np.array(rows)


LOSSY = dict(T=0.05, jitter="normal", jitter_scale=0.03, order="reorder", loss="gilbert-elliott", p_gb=0.1,
             p_bg=0.3, loss_good=0.05, loss_bad=0.8)


def test_the_same_seed_gives_the_same_run_bit_for_bit(slave):
    a = channel_outputs(slave, 300, seed=3, **LOSSY)
    b = channel_outputs(slave, 300, seed=3, **LOSSY)
    c = channel_outputs(slave, 300, seed=4, **LOSSY)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert a[-1, 7] > 0  # some packets were lost


def test_restoring_the_fmu_state_mid_run_gives_the_same_continuation(slave):
    s = slave("NetworkChannel").init(seed=9, **LOSSY)

    def run(k0, k1):
        rows = []
        for k in range(k0, k1):
            s.set(u=np.full(6, float(k)))
            s.step(0.01)
            rows.append(np.concatenate([s.get("y"), s.get("age"), s.get("lost")]))
        return np.array(rows)

    run(0, 50)
    state, t = s.fmu.getFMUstate(), s.t
    first = run(50, 150)
    s.fmu.setFMUstate(s.fmu.deSerializeFMUstate(s.fmu.serializeFMUstate(state)))
    s.t = t
    assert np.array_equal(run(50, 150), first)


def test_a_bundled_trace_file_is_read_from_the_fmu_resources(slave):
    s = slave("NetworkChannel").init(delay_model="trace", trace="file:congestion.csv")
    for _ in range(4000):
        s.step(0.01)
    assert s.get("T_nominal")[0] == pytest.approx(0.3 + (0.9 - 0.3) * (40 - 30) / 15, abs=1e-12)  # t = 40 s
    bad = slave("NetworkChannel", "bad")
    bad.set(delay_model="trace", trace="file:nowhere.csv")
    bad.fmu.enterInitializationMode()
    with pytest.raises(FMICallException):
        bad.fmu.exitInitializationMode()
    assert any("'nowhere.csv' is not one of the bundled traces (congestion.csv)" in m for m in bad.messages)


def test_the_paper_over_constant_network_channels_is_the_paper_bit_for_bit(tmp_path):
    raw = json.loads(PAPER.read_text())
    stop = {"experiment.stop_time": 25.0}
    ours = simulate(scenario.load(PAPER, stop))
    for name in ("delay_l2r", "delay_r2l"):
        raw["instances"][name]["fmu"] = "NetworkChannel"
    path = tmp_path / "paper_network.json"
    path.write_text(json.dumps(raw))
    swapped = simulate(scenario.load(path, stop))
    assert swapped.columns == ours.columns and np.array_equal(swapped.values, ours.values)
    assert swapped.summary["channels"]["delay_r2l"]["mean_delay_s"] == pytest.approx(0.5, abs=1e-12)


@pytest.mark.parametrize("name", ["varying_delay", "lossy_channel"])
def test_network_scenarios_report_their_channel_statistics(name):
    result = simulate(scenario.load(SCENARIOS / f"{name}.json", {"experiment.stop_time": 30.0}))
    channels = result.summary["channels"]
    assert set(channels) == {"delay_l2r", "delay_r2l"} and not result.summary["partial"]
    for c in channels.values():
        assert c["packets_sent"] == 6000 and c["max_delay_s"] >= c["mean_delay_s"] > 0.2
    if name == "lossy_channel":  # 4.4 % lost in bursts of 5 on average (the scenario's choices)
        assert all(0.02 < c["loss_fraction"] < 0.07 and c["longest_burst"] >= 5 for c in channels.values())
    else:
        assert channels["delay_l2r"]["max_delay_s"] == pytest.approx(0.45, abs=1e-3)
