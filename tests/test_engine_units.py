"""Known answers for the engine's small parts: signal names, the sampling rule, scenario overrides."""
import numpy as np
import pytest

from hsi_cosim.engine.observers import SampledSeries
from hsi_cosim.engine.signals import Signal, select, split_element
from hsi_cosim.errors import InputError
from hsi_cosim.scenario.overrides import apply

VECTORS = {"arm": {"X_l": ["X_l[1]", "X_l[2]", "X_l[3]"], "T": ["T"]}, "delay": {"u": [f"u[{i}]" for i in range(1, 7)]}}


def test_signal_names_parse_and_print():
    s = Signal.parse("arm.X_l[2]")
    assert s == Signal("arm", "X_l[2]") and str(s) == "arm.X_l[2]" and (s.base, s.index) == ("X_l", 2)
    assert (Signal("arm", "T").base, Signal("arm", "T").index) == ("T", None)
    assert split_element("Theta_hat_l[10]") == ("Theta_hat_l", 10) and split_element("u") == ("u", None)
    for bad in ("arm", "arm.X_l[1:2]", ".x", 3):
        with pytest.raises(ValueError):
            Signal.parse(bad)


@pytest.mark.parametrize("text,expected", [
    ("arm.X_l", ["arm.X_l[1]", "arm.X_l[2]", "arm.X_l[3]"]),
    ("delay.u[4:6]", ["delay.u[4]", "delay.u[5]", "delay.u[6]"]),
    ("delay.u[2]", ["delay.u[2]"]),
    ("arm.X_l[3]", ["arm.X_l[3]"]),
    (" arm.T ", ["arm.T"]),
])
def test_shorthand_selects_scalar_signals(text, expected):
    assert [str(s) for s in select(text, VECTORS)] == expected


@pytest.mark.parametrize("text,message", [
    ("ghost.y", "unknown instance 'ghost' (instances: arm, delay)"),
    ("arm.X", "instance 'arm' has no variable 'X'; did you mean X_l?"),
    ("delay.u[0:2]", "delay.u[0:2] is out of range: u has elements 1..6"),
    ("delay.u[5:7]", "delay.u[5:7] is out of range"),
    ("arm.T[1]", "arm.T is a scalar; it takes no index"),
    ("arm.X_l[3:1]", "out of range"),
    ("arm", "is not a signal"),
])
def test_shorthand_errors_name_what_exists(text, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("(", r"\(").replace(")", r"\)")):
        select(text, VECTORS)


def test_sampled_series_keeps_the_grid_and_the_last_point():
    s = SampledSeries(3)
    for k in range(8):  # points 0..7; grid 0, 3, 6; 7 is off the grid
        s.offer(k, 0.1 * k, np.array([k, -k]))
    s.close()
    t, v = s.data(2)
    assert np.allclose(t, [0.0, 0.3, 0.6, 0.7]) and v[:, 0].tolist() == [0, 3, 6, 7]
    on_grid = SampledSeries.for_interval(0.05, 0.01)
    for k in range(11):
        on_grid.offer(k, 0.01 * k, np.array([k]))
    on_grid.close()
    assert on_grid.data(1)[1][:, 0].tolist() == [0, 5, 10]  # nothing added when the last point is on the grid
    assert SampledSeries(2).data(4)[1].shape == (0, 4)


def test_overrides_one_mechanism():
    raw = {"instances": {"delay": {"fmu": "DelayLine"}}, "experiment": {"step": 0.005, "output_interval": 0.05}}
    apply(raw, {"experiment.step": 0.004, "delay.T": 0.3, "delay.structure.width": 3, "experiment.algorithm": None},
          "s.json")
    assert raw["experiment"] == {"step": 0.004, "output_interval": 0.048}  # the whole multiple nearest 0.05
    assert raw["instances"]["delay"] == {"fmu": "DelayLine", "parameters": {"T": 0.3}, "structure": {"width": 3}}
    apply(raw, {"experiment.step": 0.001, "experiment.output_interval": 0.01}, "s.json")
    assert raw["experiment"]["output_interval"] == 0.01  # given explicitly: kept
    for key in ("ghost.T", "delay", "experiment.a.b", "delay.structure.width.x"):
        with pytest.raises(InputError, match=f"s.json: {key}: expected 'instance.parameter'"):
            apply(raw, {key: 1}, "s.json")
