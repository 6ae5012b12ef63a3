"""The episode figures say what they show: estimates against their true values, no empty panel, every
overlaid plant visible, the torque limit drawn, file names safe for a plugin controller."""

import math
import re
from xml.etree import ElementTree

import numpy as np
import pytest

from wipmj import assembly, catalog, output
from wipmj.loop.episode import Episode
from wipmj.robot import plants, robots
from wipmj.studies import plots, study

N = 400


def episode(names=(), estimates=None, plant="mujoco") -> Episode:
    """A made-up episode of N steps at 1 kHz: tilt decaying from 0.1 rad, torques, given controller states."""
    t = np.arange(N) / 1000.0
    truth = np.zeros((N, 6))
    truth[:, 2] = 0.1 * np.exp(-5 * t)
    tau = np.column_stack([3 * np.exp(-5 * t), 2.5 * np.exp(-5 * t)])
    return Episode(
        t=t, truth=truth, estimate=truth.copy(), reference=np.zeros((N, 6)), tau_generalized=tau * [0.2, 40],
        tau_wheels=tau, saturated=np.zeros((N, 2), bool),
        estimates=np.zeros((N, 0)) if estimates is None else np.column_stack(estimates), lyapunov=np.zeros(N),
        sensors=np.zeros((N, 0)), normal_forces=np.full((N, 2), np.nan), qpos=np.zeros((N, 9)),
        qvel=np.zeros((N, 8)), estimate_names=tuple(names), status="ok", t_end_s=N / 1000.0, plant=plant,
        controller="made-up", scenario="made-up",
    )  # fmt: skip


@pytest.fixture
def drawn(monkeypatch):
    """The figure plot_episodes writes, by the text of each panel's y label."""
    figures = []
    monkeypatch.setattr(plots, "save_figure", lambda fig, path, dpi: figures.append(fig))

    def draw(*args, **kwargs):
        plots.plot_episodes(*args, path="unused.png", **kwargs)
        return {ax.get_ylabel(): ax for ax in figures[-1].axes}

    return draw


def panel(axes: dict, fragment: str):
    (ax,) = [a for label, a in axes.items() if fragment in label]
    return ax


def curves(ax) -> list:
    """The episode lines of a panel (not the horizontal reference lines axhline draws)."""
    return [ln for ln in ax.get_lines() if len(ln.get_xdata()) > 2]


def test_a_state_starting_at_zero_is_plotted_over_its_true_value(drawn):
    # One estimate starts at 0, one at 1e-4 (over its first sample: ~20000 x); both rise to their true value.
    rise = 1 - np.exp(-np.arange(N) / 50.0)
    a, b = 2.0 * rise, 1e-4 + (128.0 - 1e-4) * rise
    axes = drawn([episode(("a", "b"), [a, b])], ["mujoco"], true_values={"a": 2.0, "b": 128.0})
    ax = panel(axes, "true value")
    ys = [ln.get_ydata() for ln in curves(ax)]
    assert len(ys) == 2
    np.testing.assert_allclose(ys[0], a / 2.0)
    np.testing.assert_allclose(ys[1], b / 128.0)
    assert all(np.isfinite(y).all() and y.max() <= 1.0 + 1e-12 for y in ys)
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["a: 1.00", "b: 1.00", "true value"]
    assert any(ln.get_ydata()[0] == 1.0 for ln in ax.get_lines() if ln not in curves(ax))  # the true-value line


def test_states_without_a_true_value_are_raw_and_labelled_so(drawn):
    # A plugin's state: one known, two unknown of scales 1e-3 and 400 (each over its peak, the peak in the legend).
    x = np.linspace(0, 1, N)
    axes = drawn([episode(("k", "small", "big"), [2 * x, 1e-3 * x, 400 * x])], ["mujoco"], true_values={"k": 2.0})
    raw = panel(axes, "no true value known")
    assert "peak" in raw.get_ylabel()
    assert [t.get_text() for t in raw.get_legend().get_texts()] == ["small (peak 0.001)", "big (peak 400)"]
    assert [float(ln.get_ydata()[-1]) for ln in curves(raw)] == pytest.approx([1.0, 1.0])
    same = drawn([episode(("u", "w"), [x, 3 * x])], ["mujoco"])  # comparable scales, no truth: raw values
    assert [float(ln.get_ydata()[-1]) for ln in curves(panel(same, "raw"))] == pytest.approx([1.0, 3.0])


@pytest.mark.parametrize("names", [(), ("k", "small", "big")])
def test_no_panel_is_empty_or_unlabelled(drawn, names):
    # lqr, mpc, sliding-mode have no state: their panel shows the commanded generalized torques instead.
    x = np.linspace(0, 1, N)
    eps = [episode(names, [x * (i + 1) for i in range(len(names))] or None, p) for p in ("mujoco", "full")]
    axes = drawn(eps, ["mujoco", "full"], **({"true_values": {"k": 2.0}} if names else {}))
    assert all(label.strip() for label in axes)
    assert all(curves(ax) for ax in axes.values()), [label for label, ax in axes.items() if not curves(ax)]
    if not names:
        assert curves(panel(axes, "commanded forward tau2 [N]"))[0].get_ydata() == pytest.approx(
            eps[0].tau_generalized[:, 1]
        )


def test_every_overlaid_plant_shows_where_they_coincide(drawn):
    axes = drawn([episode(plant=p) for p in ("mujoco", "full", "paper")], ["mujoco", "full", "paper"])
    tilt = panel(axes, "tilt alpha")
    mujoco, full, paper = curves(tilt)
    # Each later line narrower and above the one before: the wider one shows at its edges and in the gaps.
    assert mujoco.get_linewidth() > full.get_linewidth() > paper.get_linewidth()
    assert mujoco.get_zorder() < full.get_zorder() < paper.get_zorder()
    assert len({str(ln.get_linestyle()) for ln in (mujoco, full, paper)}) == 3
    assert len({ln.get_color() for ln in (mujoco, full, paper)}) == 3
    legend = tilt.get_legend()
    assert [t.get_text() for t in legend.get_texts()] == ["mujoco", "full", "paper"]
    assert "coincide" in legend.get_title().get_text()


def test_the_torque_limit_is_drawn_from_the_model_file(drawn):
    path = robots.path("nxtway-gs")  # its motors' limit, not the default robot's 20 N m
    (motor,) = [a for a in ElementTree.parse(path).find("actuator") if a.get("name") == "tau_left"]
    limit = float(motor.get("ctrlrange").split()[1])  # the MJCF's own text (gear 1)
    assert limit == 0.4656 and motor.get("gear") is None
    plant = plants.make_plant("mujoco", path)
    context = assembly.figure_context(plant, catalog.make_controller("lqr", plant.params))
    assert context["tau_max"] == pytest.approx(limit) and context["true_values"] == {}
    tau = panel(drawn([episode()], ["mujoco"], **context), "wheel torque")
    flat = [ln for ln in tau.get_lines() if ln not in curves(tau)]
    assert sorted(float(ln.get_ydata()[0]) for ln in flat) == pytest.approx([-limit, limit])
    assert any("τmax" in t.get_text() for t in tau.get_legend().get_texts())


def test_the_backstepping_controller_knows_its_true_values():
    plant = plants.make_plant("mujoco")
    ctrl = catalog.make_controller("backstepping", plant.params)
    truth = assembly.figure_context(plant, ctrl)["true_values"]
    assert list(truth) == list(ctrl.state_names) and all(v and math.isfinite(v) for v in truth.values())


def test_file_safe_names_are_readable_and_distinct():
    assert output.file_safe("paper__lqr") == "paper__lqr"  # safe names stay as they are
    assert output.file_safe("paper@nxtway-gs__lqr") == "paper@nxtway-gs__lqr"
    names = ["paper__examples/pd_balancer.py:PDBalancer", "paper__examples_pd_balancer.py_PDBalancer", "a b", "a_b"]
    safe = [output.file_safe(n) for n in names]
    assert all(re.fullmatch(r"[A-Za-z0-9_.@+-]+", s) for s in safe) and len(set(safe)) == len(safe)
    assert safe[0].startswith("paper__examples_pd_balancer.py_PDBalancer")


def test_no_figure_file_name_holds_a_colon_for_a_plugin_controller(tmp_path):
    out = tmp_path / "v"
    report = study.validate(
        "paper", out, progress=None, model=None, jobs=1, duration_s=0.3, log_rate=50.0,
        controllers=["examples/pd_balancer.py:PdBalancer"], figures="all",
    )  # fmt: skip
    (case,) = report["cases"]
    assert case["name"] == "paper/pd_balancer.py:PdBalancer" and (out / case["figure"]).is_file()
    written = [p.name for p in out.rglob("*")]
    assert all(not re.search(r"[:\s]", name) for name in written), written
    assert f"]({case['figure']})" in (out / "report.md").read_text()


def test_run_plot_draws_the_torque_limit_and_the_estimates_over_their_true_values(monkeypatch, tmp_path):
    from wipmj.cli import main

    figures = []
    monkeypatch.setattr(plots, "save_figure", lambda fig, path, dpi: figures.append(fig))
    main(["run", "paper", "--plant", "full", "--duration", "1", "--plot", str(tmp_path / "f.png"), "--quiet"])
    (fig,) = figures
    axes = {ax.get_ylabel(): ax for ax in fig.axes}
    tau = panel(axes, "wheel torque")
    flat = [ln for ln in tau.get_lines() if ln not in curves(tau)]
    limit = plants.make_plant("full").params.tau_max
    assert sorted(float(ln.get_ydata()[0]) for ln in flat) == pytest.approx([-limit, limit])
    assert "its true value" in panel(axes, "controller state").get_ylabel()
