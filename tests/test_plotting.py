"""Plot functions: return a Figure, never save or show, draw the data they are given, and refuse what they cannot draw."""

import numpy as np
import pytest
from matplotlib.figure import Figure

import petlab
from petlab import plotting


@pytest.fixture(scope="module")
def short_run():
    cfg = petlab.load_paper_example().replace(horizon=1.0)
    return petlab.run_config(cfg, record_models=True)


@pytest.fixture(scope="module")
def runs():
    return plotting.explanatory_runs()


def test_plot_functions_return_figures_and_write_nothing(short_run, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cont = petlab.run_config(petlab.load_paper_example().replace(horizon=1.0), strategy="continuous")
    figs = [
        plotting.plot_states(short_run),
        plotting.plot_broadcasts(short_run),
        plotting.plot_broadcasts(short_run, t_max=0.5),
        plotting.plot_lyapunov(short_run),
        plotting.plot_lyapunov(cont),
        plotting.plot_tradeoff({"theorem3-state": short_run, "continuous": cont}),
        plotting.plot_tradeoff([short_run]),
    ]
    assert all(isinstance(f, Figure) for f in figs)
    assert list(tmp_path.iterdir()) == []


def test_plot_states_draws_every_agent_and_dimension(short_run):
    fig = plotting.plot_states(short_run)
    assert len(fig.axes) == 2
    for d, ax in enumerate(fig.axes):
        lines = ax.get_lines()
        assert len(lines) == 4
        np.testing.assert_allclose(lines[2].get_ydata()[0], short_run.x[0, 2, d])
        np.testing.assert_allclose(lines[2].get_ydata()[-1], short_run.x[-1, 2, d])


def test_plot_broadcasts_marks_each_event_at_its_time(short_run):
    fig = plotting.plot_broadcasts(short_run)
    ax = fig.axes[0]
    assert len(ax.collections) == 4  # one event collection per agent (the loop below must not run zero times)
    assert all(len(coll.get_segments()) > 0 for coll in ax.collections)
    for i, coll in enumerate(ax.collections):
        xs = sorted(seg[0, 0] for seg in coll.get_segments())
        np.testing.assert_allclose(xs, short_run.event_times(i + 1))


def test_plot_lyapunov_envelope_is_eq_voft(short_run):
    fig = plotting.plot_lyapunov(short_run)
    V_line, env_line = fig.axes[0].get_lines()[:2]
    s = short_run.system
    t = env_line.get_xdata()
    expected = (short_run.V[0] - s.N * 10.85 / s.beta) * np.exp(-s.beta * t) + s.N * 10.85 / s.beta
    np.testing.assert_allclose(env_line.get_ydata(), expected, rtol=1e-12)
    assert np.all(V_line.get_ydata() <= env_line.get_ydata() * (1 + 1e-9))


def test_plot_tradeoff_places_runs_by_count_and_disagreement(short_run):
    fig = plotting.plot_tradeoff({"x": short_run})
    (pt,) = fig.axes[0].get_lines()
    assert pt.get_xdata()[0] == short_run.broadcast_counts.sum()
    np.testing.assert_allclose(pt.get_ydata()[0], short_run.disagreement[-1])


def test_sampling_events_figure_shows_model_resets(runs):
    r = runs["fig1_fig2"]
    fig = plotting.plot_sampling_events(r, 4, first_event=1)
    x_line, y_pts = fig.axes[0].get_lines()[:2]
    ev = r.event_steps(4)
    # the model markers sit on the state at the event instants of the window
    for m in ev[1:4]:
        k = np.flatnonzero(np.isclose(y_pts.get_xdata(), r.t[m]))
        assert len(k) == 1 and np.isclose(y_pts.get_ydata()[k[0]], r.x[m, 3, 0])
    assert "[7, 8]" in fig.axes[0].get_title()


def test_discretisation_error_arrows_are_sample_differences(runs):
    r = runs["fig1_fig2"]
    fig = plotting.plot_discretisation_errors(r, 4, 3, 40)
    arrows = [a for a in fig.axes[0].texts if a.arrow_patch is not None]
    (arr,) = arrows
    (_, y0), (_, y1) = arr.xy, arr.xyann
    assert np.isclose(y0 - y1, r.x[39, 3, 0] - r.x[40, 3, 0])


def test_delayed_models_figure_marks_arrivals(runs):
    r = runs["fig4"]
    k = plotting._fig4_event(r, 1)
    fig = plotting.plot_delayed_models(r, 1, k)
    title = fig.axes[0].get_title()
    mu = r.event_steps(1)[k]
    m = r.messages
    p = m["delay_steps"][(m["sender"] == 1) & (m["event_step"] == mu)]
    assert str(p.tolist()) in title and len(set(p.tolist())) == 3


def test_figures_need_recorded_models():
    r = petlab.run_config(petlab.load_paper_example().replace(horizon=0.5))
    with pytest.raises(petlab.PetlabValueError, match="record_models=True"):
        plotting.plot_sampling_events(r, 1)
    with pytest.raises(petlab.PetlabValueError, match="record_models=True"):
        plotting.plot_delayed_models(r, 1, 1)


def test_bad_arguments_are_refused(short_run, runs):
    with pytest.raises(petlab.PetlabValueError, match="agent"):
        plotting.plot_sampling_events(short_run, 5)
    with pytest.raises(petlab.PetlabValueError, match="not neighbours"):
        plotting.plot_discretisation_errors(runs["fig1_fig2"], 1, 4, 40)
    with pytest.raises(petlab.PetlabValueError, match="t_max"):
        plotting.plot_broadcasts(short_run, t_max=0)
    with pytest.raises(petlab.PetlabValueError, match="unknown figure"):
        plotting.paper_figures(["fig8_missing"])


def test_paper_figures_selection_and_order():
    figs = plotting.paper_figures(["fig7_broadcasts_zoom", "fig5_states"])
    assert list(figs) == ["fig5_states", "fig7_broadcasts_zoom"]
