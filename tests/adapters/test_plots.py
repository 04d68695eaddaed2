"""Run plots: the PNGs are written, and the data-side helpers compute what the plots show."""

from __future__ import annotations

import math
from types import SimpleNamespace

import imageio.v3 as iio
import numpy as np
import pytest

from pneumarm.adapters.plots import DEFAULT_TOLERANCE, MoveMark, move_marks, period_average, plot_run, sampled_switches
from pneumarm.errors import ParameterError
from pneumarm.simulation.recording import SIGNALS, Recording

PERIOD = 0.020  # s: PWM carrier period of the synthetic run
SAMPLE = 0.001  # s: control period


def test_period_average_of_a_pwm_signal_is_its_duty():
    t = np.arange(0.0, 1.0, SAMPLE)
    duty = 0.3 + 0.4 * (t > 0.5)  # a duty step in the middle of the run
    phase = t - PERIOD * np.floor(t / PERIOD + 1e-9)
    valve = (phase < duty * PERIOD - 1e-9).astype(float)
    edges, mean, low, high = period_average(t, valve, PERIOD)
    assert len(edges) == len(mean) + 1 == 51
    np.testing.assert_allclose(np.diff(edges), PERIOD)
    expected = np.where(edges[:-1] >= 0.5 - 1e-9, 0.7, 0.3)
    np.testing.assert_allclose(mean, expected, atol=1e-12)  # 20 samples per period: exact
    assert np.all(low == 0.0) and np.all(high == 1.0)


def test_period_average_drops_partial_periods_and_takes_min_max():
    t = 0.005 + np.arange(90) * SAMPLE  # starts and ends inside a period
    values = np.sin(2 * np.pi * t / PERIOD) + t
    edges, mean, low, high = period_average(t, values, PERIOD)
    np.testing.assert_allclose(edges, [0.02, 0.04, 0.06, 0.08])
    for k in range(3):
        inside = (t >= edges[k] - 1e-12) & (t < edges[k + 1] - 1e-12)
        assert inside.sum() == 20
        assert mean[k] == pytest.approx(values[inside].mean(), abs=1e-12)
        assert low[k] == values[inside].min() and high[k] == values[inside].max()
    assert [len(a) for a in period_average(t[:10], values[:10], PERIOD)] == [0, 0, 0, 0]
    with pytest.raises(ParameterError, match="period"):
        period_average(t, values, 0.0)
    with pytest.raises(ParameterError, match="shape"):
        period_average(t, values[:-1], PERIOD)


def test_sampled_switches_count_state_changes():
    assert sampled_switches(np.array([0, 0, 1, 1, 0, 1, 1, 1, 0])).tolist() == [0, 0, 1, 1, 2, 3, 3, 3, 4]


def test_move_marks_from_summary_and_segments():
    summary_moves = [{"step": 2, "label": "lift", "t_start_s": 0.5, "t_end_s": 1.5, "joints": {}},
                     {"step": 4, "label": None, "t_start_s": 2.0, "t_end_s": 2.5, "joints": {}}]
    assert move_marks(summary_moves) == [MoveMark(number=2, label="lift", t_start=0.5, t_end=1.5),
                                         MoveMark(number=4, label="", t_start=2.0, t_end=2.5)]

    class Segment:  # the attributes of pneumarm.motion.trajectory.Segment that the plots read
        def __init__(self, kind, number, t_start, t_end):
            self.kind, self.number, self.label, self.t_start, self.t_end = kind, number, f"s{number}", t_start, t_end

    marks = move_marks([Segment("hold", 1, 0.0, 0.5), Segment("move", 2, 0.5, 1.0)])
    assert marks == [MoveMark(number=2, label="s2", t_start=0.5, t_end=1.0)]
    with pytest.raises(ParameterError, match="t_start_s"):
        move_marks([{"t_end_s": 1.0}])
    with pytest.raises(ParameterError, match="t_start"):
        MoveMark(number=1, label="", t_start=1.0, t_end=0.5)


def synthetic_recording(duration: float = 2.0) -> Recording:
    joints = ("lift", "base_yaw")
    n = round(duration / SAMPLE)
    rec = Recording(joints, n, nq=2)
    t = np.arange(n) * SAMPLE
    for k in range(n):  # fill it as the simulator does
        rec._time[rec.claim()] = t[k]
        rec.commit()
    for j, target in enumerate((0.05, math.radians(30.0))):
        x = target * np.clip((t - 0.5) / 0.8, 0.0, 1.0)
        duty = 0.5 + 0.2 * np.sin(2 * np.pi * t)
        phase = t - PERIOD * np.floor(t / PERIOD + 1e-9)
        valve = (phase < duty * PERIOD).astype(float)
        columns = {"command": x + 1e-4, "position": x, "velocity": np.gradient(x, t),
                   "pressure": 2e5 + 1e5 * valve, "duty": duty, "valve": valve, "air_mass": 1e-3 * t}
        for name, values in columns.items():
            rec._data[:n, SIGNALS.index(name), j] = values
    rec.switches[:] = [sampled_switches(rec.signal("valve", j))[-1] for j in joints]
    return rec


def parameters(joints):
    """The fields of ActuatorParameters that the plots read."""
    return {j: SimpleNamespace(supply_pressure=6e5, regulated_pressure=3e5, atmospheric_pressure=101.3e3,
                               pwm_period=PERIOD) for j in joints}


def test_plot_run_writes_the_four_pngs(tmp_path):
    rec = synthetic_recording()
    moves = [{"step": 2, "label": "rise", "t_start_s": 0.5, "t_end_s": 1.3, "joints": {}}]
    paths = plot_run(rec, ("slide", "hinge"), tmp_path, "synthetic", moves, parameters=parameters(rec.joints),
                     raw_pwm=True)
    assert [p.name for p in paths] == ["positions.png", "pressures.png", "duties.png", "air.png"]
    for path in paths:
        image = iio.imread(path)
        assert path.stat().st_size > 20_000
        assert image.shape[0] > 500 and image.shape[1] > 1000
        # Not blank: many distinct colours (curves, bands, text), not a uniform page.
        assert len(np.unique(image.reshape(-1, image.shape[-1])[:, :3], axis=0)) > 50


def test_plot_run_keeps_the_old_call_and_checks_its_input(tmp_path):
    rec = synthetic_recording(0.5)
    paths = plot_run(rec, ("slide", "hinge"), tmp_path)  # the call of earlier versions
    assert all(p.is_file() for p in paths)
    with pytest.raises(ParameterError, match="kinds"):
        plot_run(rec, ("slide",), tmp_path)
    with pytest.raises(ParameterError, match="tolerances"):
        plot_run(rec, ("slide", "hinge"), tmp_path, tolerances={"lift": -1.0})
    assert DEFAULT_TOLERANCE == {"slide": 0.5e-3, "hinge": math.radians(0.2)}


def test_closed_figures_are_freed_as_the_plots_go(tmp_path, monkeypatch):
    """A closed figure sits in reference cycles: without collections between figures, all four
    (their canvases' pixel buffers included) would stay in memory until the collector ran. With
    them, at most the one just drawn is still around when the next (or the caller) goes on."""
    import gc

    import matplotlib.pyplot as plt
    from matplotlib.figure import Figure

    def live_figures() -> int:
        return sum(isinstance(o, Figure) for o in gc.get_objects())  # collected or not: all tracked objects

    seen: list[int] = []
    subplots = plt.subplots

    def counting(*args, **kwargs):
        seen.append(live_figures())
        return subplots(*args, **kwargs)

    monkeypatch.setattr(plt, "subplots", counting)
    rec = synthetic_recording(0.5)
    gc.collect()
    before = live_figures()
    gc.disable()  # only the plots' own collections may free the figures
    try:
        plot_run(rec, ("slide", "hinge"), tmp_path, parameters=parameters(rec.joints))
        after = live_figures()
    finally:
        gc.enable()
    assert len(seen) == 4 and all(count <= before + 1 for count in seen), seen
    assert after <= before + 1


def circuit_recording(duration: float = 1.0) -> Recording:
    """A synthetic run: ``lift`` on the paper's circuit, ``base_yaw`` on a closed-centre 5/3 valve."""
    rec = synthetic_recording(duration)
    circuits = {"base_yaw": "closed_center_53"}
    out = Recording(rec.joints, rec.size, nq=2, circuits=circuits)
    out._time, out._data, out._qpos, out.size = rec._time, rec._data, rec._qpos, rec.size
    out.switches = rec.switches
    t = rec.times
    out._extra[:, out.extra_names.index("base_yaw.pressure2")] = 3.5e5 - 5e4 * np.sin(2 * np.pi * t)
    out._extra[:, out.extra_names.index("base_yaw.valve_spool")] = np.sign(np.sin(40 * np.pi * t)).round()
    return out


def drawn_figures(monkeypatch):
    """Keep every figure plot_run saves, by file name."""
    import pneumarm.adapters.plots as plots

    figures = {}
    save = plots._savefig

    def keep(fig, path):
        figures[path.name] = fig
        return save(fig, path)

    monkeypatch.setattr(plots, "_savefig", keep)
    return figures


def test_plots_show_chamber_2_and_every_valve_of_a_circuit(tmp_path, monkeypatch):
    """pressures.png draws p2 of a joint with chamber-2 dynamics (not of a paper joint); duties.png each valve."""
    from matplotlib.patches import StepPatch

    from pneumarm.adapters.plots import _CHAMBER2_COLOR

    figures = drawn_figures(monkeypatch)
    rec = circuit_recording()
    plot_run(rec, ("slide", "hinge"), tmp_path, parameters=parameters(rec.joints))

    def cyan_steps(ax):
        import matplotlib.colors as mc

        return [a for a in ax.patches if isinstance(a, StepPatch) and not a.get_fill()
                and mc.same_color(a.get_edgecolor(), _CHAMBER2_COLOR)]

    paper_ax, circuit_ax = figures["pressures.png"].axes[:2]
    assert cyan_steps(paper_ax) == []
    (p2,) = cyan_steps(circuit_ax)
    _, mean, _, _ = period_average(rec.times, rec.signal("pressure2", "base_yaw") / 1e3, PERIOD)
    np.testing.assert_allclose(p2.get_data().values, mean)
    assert "$p_2$" in circuit_ax.get_ylabel()
    labels = [text.get_text() for legend in figures["duties.png"].legends for text in legend.get_texts()]
    assert "valve spool" in labels and "command $u_1$ (signed)" in labels
    assert "commanded duty $u$, mean per PWM period" in labels  # the paper joint's entries stay
    assert "closed_center_53" in figures["duties.png"].axes[1].get_ylabel()
