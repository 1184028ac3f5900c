"""``catomnav view``: a trace as a self-contained page, checked in a real headless Chromium when one is installed.

The browser tests skip cleanly without Chromium (Debian's ``chromium`` package; ``scripts/test`` installs it
under CI when it runs as root).
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from catomnav.cli import main
from catomnav.runners.trace_reader import read_trace
from catomnav.runners.viewer import ViewLimits, view_data

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="no chromium installed (apt-get install chromium)")
HEADLESS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--virtual-time-budget=20000",
]


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def tower_trace(tmp_path_factory) -> Path:
    trace = tmp_path_factory.mktemp("trace") / "t.jsonl"
    assert main(["reconfigure", "--scenario", "tower-to-row", "--trace", str(trace)]) == 0
    return trace


@pytest.fixture(scope="module")
def tower_page(tower_trace) -> Path:
    page = tower_trace.with_name("v.html")
    assert main(["view", str(tower_trace), "-o", str(page)]) == 0
    return page


def chromium(page: Path, profile: Path, *flags: str, fragment: str = "") -> subprocess.CompletedProcess[str]:
    argv = [CHROMIUM, *HEADLESS, f"--user-data-dir={profile}", *flags, page.resolve().as_uri() + fragment]
    return subprocess.run(argv, capture_output=True, text=True, timeout=180, check=False)  # type: ignore[list-item]


def test_page_embeds_everything_and_fetches_nothing(tower_page):
    html = tower_page.read_text()
    assert "<script src" not in html.lower() and "<link" not in html.lower()
    assert "default-src 'none'" in html  # the page's own policy forbids any fetch
    assert "plotly.js v" in html.lower() or "plotly" in html[:1_000_000]
    assert len(html) < 8_000_000


def test_view_data_follows_the_trace(tower_trace):
    [episode] = read_trace(tower_trace)
    data = view_data(episode)
    assert len(data["t"]) == 140 and sum(len(m) // 4 for m in data["moves"]) == 292
    assert [g["name"] for g in data["groups"]] == ["other Catoms", "unit 0", "unit 1"]
    assert sorted(data["group"]).count(1) == 10 and sorted(data["group"]).count(2) == 10
    assert data["frames"] and data["targets"] and data["result"]["success"]


def test_a_long_run_is_merged_into_the_slider_limit(tower_trace):
    [episode] = read_trace(tower_trace)
    data = view_data(episode, ViewLimits(steps=50))
    assert len(data["t"]) == 47 and data["every"] == 3 and data["t"][-1] == 140
    assert sum(len(m) // 4 for m in data["moves"]) == 292 and sum(data["messages"]) == sum(view_data(episode)["messages"])


def test_too_many_catoms_is_refused_with_one_line(capsys, tower_trace, tmp_path, monkeypatch):
    import catomnav.commands.view as view_command

    monkeypatch.setattr(view_command, "VIEW_LIMITS", ViewLimits(catoms=10))
    out = tmp_path / "v.html"
    code, _, err = run(capsys, "view", str(tower_trace), "-o", str(out))
    assert code == 2 and "30 Catoms, more than the viewer's limit of 10" in err and not out.exists()


def test_a_file_that_is_not_a_trace_is_refused_and_nothing_written(capsys, tmp_path):
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"type": "header", "format": "something-else"}\n')
    out = tmp_path / "v.html"
    code, _, err = run(capsys, "view", str(bad), "-o", str(out))
    assert code == 2 and len(err.strip().splitlines()) == 1 and str(bad) in err and not out.exists()


@needs_chromium
def test_page_loads_without_errors_and_draws_any_round_in_headless_chromium(tower_page, tmp_path):
    midway = chromium(tower_page, tmp_path / "p", "--dump-dom", fragment="#step=70")
    assert midway.returncode == 0, midway.stderr[-2000:]
    assert '<body data-status="drawn">' in midway.stdout, re.findall(r'<div id="errors">.*?</div>', midway.stdout)
    assert '<div id="errors"></div>' in midway.stdout and "round 70 of 140" in midway.stdout
    assert 'class="main-svg"' in midway.stdout and "gl-container" in midway.stdout  # plotly drew the chart and the 3D scene


@needs_chromium
def test_screenshot_of_the_page_shows_the_scene(tower_page, tmp_path):
    from matplotlib.image import imread

    shot = tmp_path / "shot.png"
    done = chromium(tower_page, tmp_path / "p", f"--screenshot={shot}", "--window-size=1200,900")
    assert done.returncode == 0 and shot.is_file(), done.stderr[-2000:]
    pixels = imread(shot)[..., :3]
    drawn = (pixels < 0.9).any(axis=2)
    assert drawn.mean() > 0.03  # not a blank page
    colours = {tuple(p) for p in (pixels[::4, ::4].reshape(-1, 3) * 255).astype(int)}
    assert len(colours) > 50  # Catoms in unit colours, paths, frames and the chart
    orange = ((pixels[..., 0] > 0.9) & (pixels[..., 1] > 0.4) & (pixels[..., 1] < 0.6) & (pixels[..., 2] < 0.2)).sum()
    assert orange > 100  # unit 1's Catoms and paths are drawn in its colour


def test_reconfigure_render_colours_the_units_and_draws_their_paths(capsys, tmp_path):
    from matplotlib.image import imread

    out = tmp_path / "r.png"
    code, _, _ = run(capsys, "reconfigure", "--scenario", "tower-to-row", "--faults", "1", "--render", str(out))
    pixels = imread(out)[..., :3]
    blue = (
        (abs(pixels[..., 0] - 0x1F / 255) < 0.06) & (abs(pixels[..., 1] - 0x77 / 255) < 0.06) & (pixels[..., 2] > 0.6)
    ).sum()
    orange = ((pixels[..., 0] > 0.9) & (abs(pixels[..., 1] - 0x7F / 255) < 0.08) & (pixels[..., 2] < 0.2)).sum()
    red = ((pixels[..., 0] > 0.9) & (pixels[..., 1] < 0.15) & (pixels[..., 2] < 0.15)).sum()
    assert code == 0 and blue > 200 and orange > 200  # unit 0 and unit 1, their Catoms and paths
    assert red > 20  # the fault's cross
