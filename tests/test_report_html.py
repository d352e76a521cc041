"""report.html: written with results.nc, self-contained, every figure embedded and rendered.

``mechcal run`` on a copy of the example (with its truth file) runs once per
module; the browser test opens the page in headless Chromium (skipped where
Chromium is not installed) and reads back, from the page itself, whether each
image decoded and how tall the page is.
"""

from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess
from html.parser import HTMLParser

import numpy as np
import pytest
from _cli_util import EXAMPLE

from mechcal.core.units import small_length

FILES = ("pipeline.yaml", "calibration.csv", "calibration.truth.yaml", "validation.csv")
#: The figures of the example (no subspace, self-calibration or compensation stage).
EXAMPLE_FIGURES = {"errors_calibration", "errors_validation", "residual_histograms", "distance_histogram",
                   "singular_spectrum", "correlation"}
MAX_BYTES = 2_000_000


class _Refs(HTMLParser):
    """Every attribute value that can load something, by (tag, attribute)."""

    def __init__(self):
        super().__init__()
        self.refs, self.tags = [], []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        for k, v in attrs:
            if k in ("src", "href", "srcset", "action", "data", "poster", "xlink:href"):
                self.refs.append((tag, k, v or ""))


@pytest.fixture(scope="module")
def run(cli, tmp_path_factory):
    d = tmp_path_factory.mktemp("report_html")
    for name in FILES:
        shutil.copyfile(EXAMPLE / name, d / name)
    proc = cli("run", "pipeline.yaml", "--output", "out", cwd=d)
    assert proc.returncode == 0, proc.stderr
    return d / "out", proc


@pytest.fixture(scope="module")
def page(run):
    return (run[0] / "report.html").read_text(encoding="utf-8")


def test_written_with_the_results_in_one_directory(run):
    out, proc = run
    figures = sorted(p.name for p in (out / "figures").iterdir())
    assert figures == sorted(f"{n}.png" for n in EXAMPLE_FIGURES)
    assert sorted(p.name for p in out.iterdir()) == [".mechcal-files", "figures", "parameters.csv",
                                                     "report.html", "results.nc"]
    listed = (out / ".mechcal-files").read_text(encoding="utf-8").split()
    assert sorted(listed) == sorted(["parameters.csv", "report.html", "results.nc"]
                                    + [f"figures/{f}" for f in figures])
    assert f"and {len(figures)} figures in out/figures" in proc.stdout


def test_self_contained(page):
    p = _Refs()
    p.feed(page)
    assert p.refs, "no image at all"
    for tag, attr, value in p.refs:
        assert value.startswith("data:image/png;base64,") and tag == "img", (tag, attr, value[:80])
    assert not re.search(r"(?i)\b(?:https?:)?//[a-z0-9.-]+\.[a-z]{2,}", page.replace("data:image", "")), \
        "an address in the page"
    assert not re.search(r"(?i)url\(|@import|<link|<script|<iframe", page)
    assert page.startswith("<!DOCTYPE html>") and '<meta charset="utf-8">' in page


def test_every_figure_embedded_is_the_png_written(run, page):
    out, _ = run
    embedded = dict(re.findall(r'<img src="data:image/png;base64,([A-Za-z0-9+/=]+)"[^>]*data-figure="(\w+)"',
                               page))
    by_name = {name: base64.b64decode(data) for data, name in embedded.items()}
    assert set(by_name) == EXAMPLE_FIGURES
    import matplotlib.image as mpimg

    for name, png in by_name.items():
        assert png == (out / "figures" / f"{name}.png").read_bytes(), name
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        img = mpimg.imread(out / "figures" / f"{name}.png")
        h, w = img.shape[:2]
        assert 600 <= w <= 1200 and 250 <= h <= 1000, (name, img.shape)
        assert img[..., :3].std() > 0.05, f"{name} looks blank"


def test_size(run):
    out, _ = run
    assert (out / "report.html").stat().st_size < MAX_BYTES


def test_the_numbers_of_the_page(run, page):
    """The headline, the verdict and the strong correlations, against results.nc."""
    import xarray as xr

    out, _ = run
    with xr.open_dataset(out / "results.nc") as ds:
        ds = ds.load()
    before, after = ds["validation_residual_nominal"].values, ds["validation_residual"].values
    rms = [np.sqrt(np.mean(np.sum(e**2, axis=1))) for e in (before, after)]
    assert (f"Validation data (357 poses), distance RMS: <b>{small_length(rms[0], 'mm')}</b> at the design "
            f"values, <b>{small_length(rms[1], 'mm')}</b> after calibration") in page
    assert '<div class="verdict explains" id="verdict">Verdict: the fit explains the data' in page
    corr = ds["correlation"].values
    names = list(ds["parameter"].values)
    strong = {(names[i], names[j]) for i in range(len(names)) for j in range(i + 1, len(names))
              if abs(corr[i, j]) > 0.9}
    assert strong == {("x1P2", "y1P2"), ("l3", "y4V"), ("l4", "x4V")}
    for a, b in strong:
        assert re.search(rf"<span class='strong'>{a}~{b} [+-]0\.9\d\d</span>", page), (a, b)
    assert "Identified vs true (simulated data: calibration.truth.yaml; machine seed 7" in page
    assert "± s.e." in page and "µrad" in page


class _Tables(HTMLParser):
    """The cells of every table: ``[[(tag, colspan, text) per cell] per row] per table``; and the
    tags outside tables."""

    def __init__(self):
        super().__init__()
        self.tables, self.cell, self.pre = [], None, 0

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "table":
            self.tables.append([])
        elif tag == "tr":
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self.cell = [tag, int(a.get("colspan", 1)), ""]
        elif tag == "pre":
            self.pre += 1

    def handle_data(self, data):
        if self.cell is not None:
            self.cell[2] += data

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self.cell is not None:
            self.tables[-1][-1].append(tuple(self.cell))
            self.cell = None


def _parsed(page):
    p = _Tables()
    p.feed(page)
    return p


def test_every_table_is_a_table(page):
    """Every table of the page is an HTML table whose rows all span its columns, no cell empty and
    numbers with their units; the only preformatted block is the text report."""
    p = _parsed(page)
    assert len(p.tables) >= 7 and p.pre == 1
    for rows in p.tables:
        widths = {sum(span for _, span, _ in row) for row in rows}
        assert len(widths) == 1, rows[:3]
        for row in rows:
            for tag, _, text in row:
                assert tag == "th" or text.strip(), row
    errors = next(t for t in p.tables if [c[2] for c in t[-2]][:1] == ["yV"])
    assert [c[2] for c in errors[2]] == ["output"] + ["RMS", "max"] * 4
    assert all(re.fullmatch(r"-?[\d.]+ (µm|mm)", c[2]) for c in errors[-1][1:])


def test_what_the_numbers_mean(page):
    """The verdict's numbers in a clause; one calibrability C with the others in a details element;
    change / s.e. explained; the report's date and time (UTC, ISO 8601) in the provenance."""
    box = re.search(r'<div class="verdict explains" id="verdict">(.*?)</div></div>', page, re.S)[1]
    assert re.search(r'<div class="meaning">\(&quot;0\.\d+ times the stated sigma&quot;: the residuals, '
                     r"divided by the measurement noise stated in weights.sigma", box)
    assert re.search(r"<p>Calibrability C = cond\(JᵀJ\) = 2\.\d+e\+06 \(lengths in m, angles in rad: the "
                     r"paper&#x27;s convention.*?</p><details><summary>C in the other conventions"
                     r"</summary><p>C in the parameters&#x27; own units \(mm, rad\): \d\.\d+e\+11; with "
                     r"unit-norm columns", page)
    assert "change / s.e.: the change in standard errors" in page
    assert re.search(r"<td class='l'>report_time</td><td class='l'>\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ "
                     r"\(UTC\)</td>", page)
    assert "it excludes the probing noise, which the measured validation RMS above includes" in page


def test_no_report(cli, tmp_path, run):
    d = tmp_path
    for name in FILES:
        shutil.copyfile(EXAMPLE / name, d / name)
    shutil.copytree(run[0], d / "out")                        # a results directory with a report...
    proc = cli("run", "pipeline.yaml", "--output", "out", "--no-report", "--quiet", cwd=d)
    assert proc.returncode == 0, proc.stderr
    # ...replaced whole: no stale report or figure stays beside the new results
    assert sorted(p.name for p in (d / "out").iterdir()) == [".mechcal-files", "parameters.csv", "results.nc"]


def test_a_file_of_the_user_in_figures_is_never_removed(tmp_path, run):
    """The manifest lists the figures: a results directory with them is replaced, one with a file
    of the user's among them is not (what ``mechcal run`` does with it: write_results)."""
    from mechcal.errors import UserError
    from mechcal.io.atomic import replace_directory
    from mechcal.io.results import RESULT_FILES

    out = tmp_path / "out"
    shutil.copytree(run[0], out)
    (out / "figures" / "mine.png").write_bytes(b"user's")
    with pytest.raises(UserError, match=r"files mechcal did not write \(figures/mine\.png\)"):
        replace_directory(out, {"results.nc": b"new"}, owned=RESULT_FILES)
    assert (out / "figures" / "mine.png").read_bytes() == b"user's"
    assert (out / "results.nc").read_bytes() == (run[0] / "results.nc").read_bytes()
    (out / "figures" / "mine.png").unlink()
    replace_directory(out, {"results.nc": b"new"}, owned=RESULT_FILES)
    assert sorted(p.name for p in out.iterdir()) == [".mechcal-files", "results.nc"]


def test_write_results_takes_only_report_files(tmp_path):
    from mechcal.io.results import write_results

    for bad in ("../x.png", "figures/../../x.png", "figures/a/b.png", "other.html", "figures/x.svg"):
        with pytest.raises(ValueError, match="not a report file"):
            write_results(_NoDataset(), tmp_path / "out", report={bad: b""})
    assert not (tmp_path / "out").exists()


class _NoDataset:
    """A result whose dataset is never needed: the report names are checked first."""

    @property
    def dataset(self):
        raise AssertionError("the report's names are checked before anything is written")

    def parameter_table(self):
        return []


# --------------------------------------------------------------------------- the stages' figures
def test_nondominated_against_brute_force():
    from mechcal.stages.subspace.figures import _nondominated

    rng = np.random.default_rng(4)
    F = rng.normal(size=(60, 2))
    F[5] = np.nan
    brute = np.array([np.isfinite(F[i]).all() and not any(
        np.all(F[j] <= F[i]) and np.any(F[j] < F[i]) for j in range(len(F)) if np.isfinite(F[j]).all())
        for i in range(len(F))])
    assert np.array_equal(_nondominated(F), brute) and brute.sum() >= 2


@pytest.fixture(scope="module")
def unmodelled_run(mechcal_cache_dir):
    """The example's machine with errors the model lacks, compensated by a residual map."""
    import warnings

    from mechcal.errors import FitWarning
    from mechcal.pipeline.run import prepare, run_stages

    pipe = {"mechanism": {"name": "trijoint_900h"},
            "data": {"calibration": str(EXAMPLE / "unmodelled_calibration.csv"),
                     "validation": str(EXAMPLE / "unmodelled_validation.csv")},
            "weights": {"sigma": {"xV": 0.002, "yV": 0.002}},
            "compensation": {"method": "residual_map", "folds": 3, "residual_map": {"smoothing": 1.0}}}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FitWarning)
        prep = prepare(pipe)
        result, _ = run_stages(prep)
    return prep, result


def test_after_compensation_errors_are_the_stages_own(unmodelled_run):
    """The compensated error vectors the report draws give the stage's own validation RMS and max."""
    from mechcal.report import collect

    prep, r = unmodelled_run
    o = r.stages["compensation"]
    view = collect(r, prep.mechanism, prep.run.data).get("validation")
    label, R = view.compensated
    assert label == "compensated (residual map)"
    score = o.validation["residual_map"]
    assert np.sqrt(np.mean(R**2)) == pytest.approx(score.rms, rel=1e-9)
    assert np.abs(R).max() == pytest.approx(score.max, rel=1e-9)
    assert np.sqrt(np.mean(view.errors.after**2)) == pytest.approx(o.validation["none"].rms, rel=1e-9)


@pytest.mark.slow
def test_compensation_figures(unmodelled_run):
    from mechcal.report import report_files

    prep, r = unmodelled_run
    files = report_files(r, prep.mechanism, prep.run.data)
    names = {n.split("/")[1][:-4] for n in files if n.startswith("figures/")}
    assert {"compensation_map", "compensation_scores", "errors_validation"} <= names
    page = files["report.html"].decode()
    assert "<h2>Compensation</h2>" in page and "Compensation stage: residual map applied" in page
    assert "could not be drawn" not in page


@pytest.fixture(scope="module")
def subspace_page(mechcal_cache_dir):
    from mechcal.pipeline.run import prepare, run_stages
    from mechcal.report import report_files

    pipe = {"mechanism": {"name": "trijoint_900h"},
            "data": {"calibration": str(EXAMPLE / "calibration.csv"),
                     "validation": str(EXAMPLE / "validation.csv")},
            "weights": {"sigma": {"xV": 0.002, "yV": 0.002}},
            "subspace": {"iterations": 2, "free_directions": 1,
                         "optimizer": {"name": "nsga2", "population": 12, "evaluations": 120, "seed": 1},
                         "select": "knee"}}
    prep = prepare(pipe)
    r, _ = run_stages(prep)
    return r, report_files(r, prep.mechanism, prep.run.data)


@pytest.mark.slow
def test_subspace_figure_and_table(subspace_page):
    r, files = subspace_page
    assert "figures/pareto.png" in files
    page = files["report.html"].decode()
    assert "<h2>Weak-subspace stage</h2>" in page and 'data-figure="pareto"' in page
    assert "could not be drawn" not in page
    # the stage's objectives: a table in µm (no preformatted block), the summary a paragraph
    section = page[page.index("<h2>Weak-subspace stage</h2>"):page.index("<h2>The text report</h2>")]
    assert "<pre>" not in section and "<p>Subspace stage: NSGA-II" in section
    p = _parsed(section)
    (objectives,) = p.tables
    assert [c[2] for c in objectives[0]] == ["solution", *r.subspace.objective_labels]
    cells = [c[2] for row in objectives[1:] for c in row[1:] if c[0] == "td"]
    assert cells and all(re.fullmatch(r"-?[\d.]+ (µm|mm)|-", c) for c in cells), cells


# --------------------------------------------------------------------------- in a browser
def _chromium():
    return shutil.which("chromium") or shutil.which("chromium-browser")


PROBE = """<script>
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  document.title = 'PROBE' + JSON.stringify({
    n: imgs.length,
    decoded: imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length,
    widths: imgs.map(function (i) { return i.naturalWidth; }),
    shown: imgs.map(function (i) { return i.getBoundingClientRect().width; }),
    height: document.documentElement.scrollHeight,
    width: document.documentElement.scrollWidth,
    wide: Array.prototype.slice.call(document.querySelectorAll('div.table')).filter(function (d) {
      return d.scrollWidth > d.clientWidth;
    }).map(function (d) { return d.querySelector('table').className; })});
});
</script>"""


def _browser(*args, timeout=120):
    return subprocess.run([_chromium(), "--headless", "--disable-gpu", "--no-sandbox", "--hide-scrollbars",
                           "--no-first-run", "--disable-extensions", *args], capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.slow
@pytest.mark.skipif(_chromium() is None, reason="Chromium is not installed (apt-get install chromium; "
                                                "the browser test then opens report.html)")
def test_renders_in_chromium(run, page, tmp_path):
    """Every figure decodes in the browser, fits the page, and the page is of a sensible height."""
    probed = tmp_path / "probed.html"
    probed.write_text(page.replace("</body>", PROBE + "</body>"), encoding="utf-8")
    proc = _browser("--window-size=1200,900", "--virtual-time-budget=10000", "--dump-dom", probed.as_uri())
    m = re.search(r"<title>PROBE(\{.*?\})</title>", proc.stdout)
    assert m, proc.stdout[:500] + proc.stderr[-2000:]
    info = json.loads(m[1].replace("&quot;", '"'))
    assert info["n"] == info["decoded"] == len(EXAMPLE_FIGURES), info
    import matplotlib.image as mpimg

    order = re.findall(r'data-figure="(\w+)"', page)
    for name, w, shown in zip(order, info["widths"], info["shown"]):
        assert w == mpimg.imread(run[0] / "figures" / f"{name}.png").shape[1], name
        assert 0 < shown <= 1060, (name, shown)
    assert info["width"] <= 1200, "the page is wider than the window"
    assert 3000 < info["height"] < 12000, info["height"]
    assert info["wide"] == [], "tables wider than the page (they scroll)"

    shot = tmp_path / "shot.png"
    proc = _browser("--window-size=1200,2400", f"--screenshot={shot}", (run[0] / "report.html").as_uri())
    assert shot.exists(), proc.stderr[-2000:]
    img = mpimg.imread(shot)
    assert img.shape[:2] == (2400, 1200)
    ink = (img[..., :3].mean(axis=2) < 0.9).mean()
    assert 0.03 < ink < 0.6, f"the screenshot is {ink:.0%} ink: blank or broken"


@pytest.mark.slow
@pytest.mark.skipif(_chromium() is None, reason="Chromium is not installed (apt-get install chromium; "
                                                "the browser test then opens report.html)")
def test_subspace_page_fits_in_chromium(subspace_page, tmp_path):
    """Three data sets side by side: every table fits the page (none scrolls sideways)."""
    page = subspace_page[1]["report.html"].decode()
    probed = tmp_path / "probed.html"
    probed.write_text(page.replace("</body>", PROBE + "</body>"), encoding="utf-8")
    proc = _browser("--window-size=1200,900", "--virtual-time-budget=10000", "--dump-dom", probed.as_uri())
    m = re.search(r"<title>PROBE(\{.*?\})</title>", proc.stdout)
    assert m, proc.stdout[:500] + proc.stderr[-2000:]
    info = json.loads(m[1].replace("&quot;", '"'))
    assert info["width"] <= 1200 and info["wide"] == [], info
