"""The committed figures against freshly drawn ones, and byte-determinism of saving.

The figures are drawn by the same library functions the notebooks call
(``petlab.plotting.paper_figures``), so a change in the simulator or the plotting code
that moves a figure fails here, not only in a picture.
"""

import json

import numpy as np
import pytest
from matplotlib.testing.compare import compare_images

import petlab
from petlab import plotting
from petlab.paths import FIGURES

#: RMS tolerance of ``compare_images`` (0-255 grey levels).  Text rendering may differ
#: slightly between FreeType builds; a moved curve or event gives far larger values.
TOLERANCE = 2.0


@pytest.fixture(scope="module")
def fresh(tmp_path_factory):
    folder = tmp_path_factory.mktemp("figures")
    figs = plotting.paper_figures()
    for stem, fig in figs.items():
        plotting.save_figure(fig, stem, folder, formats=("png",))
    import matplotlib.pyplot as plt

    plt.close("all")
    return folder


@pytest.mark.parametrize("stem", plotting.PAPER_FIGURES)
def test_committed_png_matches_fresh_drawing(fresh, stem):
    committed = FIGURES / f"{stem}.png"
    assert committed.is_file(), f"{committed} is missing: run `make figures`"
    assert (FIGURES / f"{stem}.pdf").is_file()
    result = compare_images(str(committed), str(fresh / f"{stem}.png"), tol=TOLERANCE, in_decorator=True)
    assert result is None, f"{stem}: committed figure differs from a fresh drawing (rms {result['rms']:.2f}); run `make figures`"


def test_a_moved_curve_is_detected(fresh, tmp_path):
    """The tolerance is small enough to catch a real change (the comparison can fail)."""
    cfg = petlab.load_paper_example()
    moved = petlab.run_config(cfg, eta=2 * cfg.eta)
    plotting.save_figure(plotting.plot_broadcasts(moved), "moved", tmp_path, formats=("png",))
    result = compare_images(str(fresh / "fig6_broadcasts.png"), str(tmp_path / "moved.png"), tol=TOLERANCE,
                            in_decorator=True)
    assert result is not None and result["rms"] > TOLERANCE


def test_saving_twice_gives_identical_bytes(tmp_path):
    cfg = petlab.load_paper_example().replace(horizon=2.0)
    r = petlab.run_config(cfg)
    fig = plotting.plot_states(r)
    a = plotting.save_figure(fig, "once", tmp_path / "a")
    b = plotting.save_figure(fig, "once", tmp_path / "b")
    fig2 = plotting.plot_states(petlab.run_config(cfg))
    c = plotting.save_figure(fig2, "once", tmp_path / "c")
    for pa, pb, pc in zip(a, b, c):
        assert pa.read_bytes() == pb.read_bytes() == pc.read_bytes(), pa.suffix
    assert b"CreationDate" not in a[0].read_bytes()  # PDF without a date


def test_meta_json_records_every_figure():
    meta = json.loads((FIGURES / "meta.json").read_text())
    assert set(plotting.PAPER_FIGURES) <= set(meta["figures"])  # other notebooks may add their figures
    assert meta["petlab_version"] == petlab.__version__
    assert "git_commit" not in meta and "numpy" in meta["package_versions"]
    fig6 = meta["figures"]["fig6_broadcasts"]
    assert fig6["params"]["seed"] == 0 and fig6["strategy"] == "theorem3-state"
    assert fig6["summary"]["broadcasts"] == [16, 8, 10, 26]
    assert meta["figures"]["fig4_per_neighbour_delays"]["params"]["delays"]["mode"] == "per-neighbour"


def test_write_figure_meta_is_deterministic_and_merges(tmp_path):
    r = petlab.run_config(petlab.load_paper_example().replace(horizon=0.5))
    plotting.write_figure_meta({"b": plotting._run_record(r)}, tmp_path)
    plotting.write_figure_meta({"a": plotting._run_record(r)}, tmp_path)
    first = (tmp_path / "meta.json").read_bytes()
    plotting.write_figure_meta({"a": plotting._run_record(r)}, tmp_path)
    assert (tmp_path / "meta.json").read_bytes() == first
    assert list(json.loads(first)["figures"]) == ["a", "b"]
    assert not list(tmp_path.glob(".*.tmp"))  # atomic: no temporary left behind


def test_example_figures_show_the_run(fresh):
    """Fig. 6 draws one mark per broadcast (initial exchange included)."""
    r = petlab.run_config(petlab.load_paper_example())
    fig = plotting.plot_broadcasts(r)
    segs = sum(len(c.get_segments()) for c in fig.axes[0].collections)
    assert segs == int(r.broadcast_counts.sum()) == 60
    zoom = plotting.plot_broadcasts(r, t_max=3.0)
    assert sum(len(c.get_segments()) for c in zoom.axes[0].collections) == int(np.sum(r.triggered[: 1501]))
