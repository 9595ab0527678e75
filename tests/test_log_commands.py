"""``comanip inspect``, ``plot``, ``recover`` through the real command line, and the shipped Foxglove layout."""

from __future__ import annotations

import itertools
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from comanip import cli
from comanip.data import penducobot_urdf
from comanip.log import Topic, layout_path, part_path
from comanip.log.schemas import STATE_FIELDS, TOPICS
from comanip.model import PlanarArm

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_log_writer import synthetic_recording, write_log

SCENARIO = {"name": "penducobot-synthetic", "controller": {"threshold_pos": 4.475, "threshold_neg": -4.45}}
METRICS = {"peak_speed": 0.21, "collinearity_cruise_mean_deg": 0.4, "sway_max_deg": 1.5,
           "tracking_rms_rad": [1e-3, 2e-2], "sway_settling_time_s": None}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    arm = PlanarArm.from_urdf(penducobot_urdf())
    path = tmp_path_factory.mktemp("cmd") / "run.mcap"
    write_log(path, arm, synthetic_recording(arm, duration=4.0), scenario=SCENARIO, metrics=METRICS)
    return path


def test_inspect_lists_topics_counts_duration_and_metrics(run, capsys):
    assert cli.main(["inspect", str(run)]) == 0
    out = capsys.readouterr().out
    for topic, schema in TOPICS.items():
        if topic == Topic.MESHES:  # written only for a robot with mesh visuals (the penducobot has none)
            assert topic not in out
            continue
        assert topic in out and schema in out
    assert "/comanip/state" in out and " 4000 " in out and "duration 3.999 s" in out
    assert "status    completed" in out and "peak_speed" in out and "[0.001, 0.02]" in out
    assert "joints theta, phi (active theta; passive phi)" in out
    assert cli.main(["inspect", "--json", str(run)]) == 0
    data = json.loads(capsys.readouterr().out)
    counts = {t["topic"]: t["count"] for t in data["topics"]}
    assert counts["/comanip/state"] == 4000 and counts[Topic.TF] == 200  # 4 s at 50 Hz
    assert data["metrics"]["peak_speed"] == 0.21 and data["duration_s"] == pytest.approx(3.999)


def test_plot_regenerates_the_figures_from_the_log_alone(run, tmp_path, capsys):
    png = tmp_path / "fig.png"
    assert cli.main(["plot", str(run), "-o", str(png)]) == 0
    assert f"wrote {png}" in capsys.readouterr().out
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 30_000


def test_plot_streams_the_log_and_never_reads_it_whole(run, tmp_path, monkeypatch, capsys):
    """``comanip plot`` makes one pass with mcap's stream reader: the whole-log reader and the indexed
    reader's message iteration are never called."""
    import mcap.reader

    from comanip.log import reader

    def refuse(*a, **kw):
        raise AssertionError("plot read the whole log")

    monkeypatch.setattr(reader, "read_log", refuse)
    monkeypatch.setattr(mcap.reader.SeekingReader, "iter_messages", refuse)
    png = tmp_path / "fig.png"
    assert cli.main(["plot", str(run), "-o", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("dpi", ["0", "-5", "100000"])
def test_plot_refuses_a_resolution_out_of_range(run, tmp_path, capsys, dpi):
    assert cli.main(["plot", str(run), "-o", str(tmp_path / "x.png"), "--dpi", dpi]) == 2
    err = capsys.readouterr().err
    assert "--dpi" in err and "10 to 1200" in err and err.count("\n") == 1


def test_min_max_bins_keep_each_pixels_extremes():
    """Against a loop over the bins: per bin the smallest and largest value and when they occur, whatever
    the batches' cut and order; the decimated curve passes through them in time order."""
    from comanip.log.plot import MinMaxBins

    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0.0, 10.0, 5000))
    y = np.column_stack([np.sin(3 * t) + 0.1 * rng.standard_normal(5000), rng.standard_normal(5000)])
    phase = np.array(["STOP", "RISE", "CRUISE", "FALL"])[(t // 2.5).astype(int)]
    dec = MinMaxBins(37, 0.0, 10.0, 2)
    cut = [0, 1, 700, 701, 2500, 5000]
    for a, b in itertools.pairwise(cut):
        order = rng.permutation(b - a) + a  # a batch need not be sorted
        dec.add(t[order], y[order], phase[order])
    width = 10.0 / 37
    for k in range(37):
        inside = (t >= k * width) & (t < (k + 1) * width) if k < 36 else t >= k * width
        for j in range(2):
            lo, hi = np.argmin(np.where(inside, y[:, j], np.inf)), np.argmax(np.where(inside, y[:, j], -np.inf))
            assert dec.lo[k, j] == y[lo, j] and dec.t_at_lo[k, j] == t[lo]
            assert dec.hi[k, j] == y[hi, j] and dec.t_at_hi[k, j] == t[hi]
    x, _ = dec.curve(1)
    assert len(x) == 2 * 37 and np.all(np.diff(x) >= 0)
    assert dec.peak(1) == np.max(np.abs(y[:, 1]))
    bands = dec.bands()
    assert [b[2] for b in bands] == ["STOP", "RISE", "CRUISE", "FALL"]
    for (_, b, _), edge in zip(bands, (2.5, 5.0, 7.5)):
        assert abs(b - edge) <= width  # to a pixel


def test_plot_without_matplotlib_says_how_to_install(run, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    assert cli.main(["plot", str(run), "-o", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "pip install comanip[plot]" in err and err.count("\n") == 1


def test_recover_says_how_many_it_kept(run, tmp_path, capsys):
    data = run.read_bytes()
    broken = part_path(tmp_path / "cut.mcap")
    broken.write_bytes(data[: len(data) * 2 // 3])
    out = tmp_path / "cut.mcap"  # the canonical call: cut.mcap.part -> cut.mcap
    assert cli.main(["recover", str(broken), str(out)]) == 0
    text = capsys.readouterr().out
    assert text.startswith("kept ") and "/comanip/state" in text and "bytes dropped" in text
    assert cli.main(["inspect", str(out)]) == 0


def test_unfinished_files_get_a_one_line_error_that_points_to_recover(run, tmp_path, capsys):
    broken = tmp_path / "half.mcap"
    broken.write_bytes(run.read_bytes()[:5000])
    for command in (["inspect", str(broken)], ["plot", str(broken), "-o", str(tmp_path / "p.png")]):
        assert cli.main(command) == 2
        err = capsys.readouterr().err
        assert "comanip recover" in err and err.count("\n") == 1
    assert cli.main(["inspect", str(tmp_path / "missing.mcap")]) == 2
    assert "not found" in capsys.readouterr().err


def _leaves(node):
    if isinstance(node, str):
        yield node
    else:
        assert set(node) >= {"first", "second", "direction"} and node["direction"] in ("row", "column")
        yield from _leaves(node["first"])
        yield from _leaves(node["second"])


def test_the_shipped_layout_is_a_classic_foxglove_layout_of_this_log():
    layout = json.loads(layout_path().read_text())
    assert set(layout) == {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"}
    panels = layout["configById"]
    assert sorted(_leaves(layout["layout"])) == sorted(panels)
    kinds = {pid.split("!")[0] for pid in panels}
    assert kinds == {"3D", "Plot", "StateTransitions", "RosOut", "RawMessages"}
    three_d = panels["3D!comanip"]
    urdf = [layer for layer in three_d["layers"].values() if layer["layerId"] == "foxglove.Urdf"]
    assert urdf and urdf[0]["sourceType"] == "topic" and urdf[0]["topic"] == "/robot_description"
    assert three_d["followTf"] == "world"
    fields = {name for name, _, _ in STATE_FIELDS}
    for pid, cfg in panels.items():
        for p in cfg.get("paths", []):
            topic, _, path = p["value"].partition(".")
            assert topic in TOPICS and path.split("[")[0] in fields, (pid, p["value"])
        for key in ("topicToRender", "topicPath"):
            if key in cfg:
                assert cfg[key] in TOPICS
        for topic in three_d["topics"]:
            assert topic in TOPICS
    assert panels["RosOut!events"]["topicToRender"] == "/comanip/events"


@pytest.mark.parametrize("command", ["inspect", "plot", "recover", "layout"])
def test_help_keeps_its_description_under_python_OO(command):
    """``python -OO`` strips docstrings: the subcommands' --help text must not come from them."""
    import subprocess

    out = subprocess.run([sys.executable, "-OO", "-m", "comanip.cli", command, "--help"], capture_output=True,
                         text=True, timeout=120, check=True).stdout
    usage, description = out.split("\n\n")[:2]
    assert usage.startswith(f"usage: comanip {command}")
    assert len(description.split()) >= 10 and not description.lstrip().startswith(("positional", "options")), out
