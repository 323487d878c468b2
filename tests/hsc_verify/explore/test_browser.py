"""The explorer's page in a real browser: Debian's headless Chromium, driven by Playwright.

Oracles: ``hsc-verify simulate --json`` (subprocess) for the point the test
clicks on the map (every value the metrics table shows, exactly, and the
visible text to its displayed precision); the server's one-line refusal for
a bad input. The screenshots of the map view and of a run view are written
to ``validation/reports/explorer/`` (``map.png``, ``run.png``, ``phone.png``,
``compare.png``) on every run.

Skipped, with the reason, where ``chromium`` or ``playwright`` is missing
(``.ci/run`` installs Chromium; ``pip install -e '.[dev]'`` installs
Playwright; no ``playwright install`` is needed).
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import quote

import pytest

from hsc_verify.config import load_config
from hsc_verify.maps.conventions import interaction_class, thresholds
from tests.conftest import REPO

from .conftest import POINTS, Running

SHOTS = REPO / "validation" / "reports" / "explorer"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
#: Displayed numbers carry 6 significant digits (5 after the point in exponent form).
SHOWN_RTOL = 1e-4


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    chromium = shutil.which("chromium")
    if chromium is None:
        pytest.skip("Debian's chromium is not installed (apt-get install chromium; .ci/run "
                    "installs it when missing)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed (pip install -e '.[dev]')")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


class Tab:
    """A browser page that records uncaught script errors and requests off the server.

    ``ctx``: a context to open the page in (its HTTP cache holds Plotly.js, parsed once);
    None: a new context, closed with the tab.
    """

    def __init__(self, browser: Any, origin: str, ctx: Any = None) -> None:
        self.own = ctx is None
        self.ctx = ctx if ctx is not None else browser.new_context(
            viewport={"width": 1440, "height": 900}, device_scale_factor=1)
        self.page = self.ctx.new_page()
        self.errors: list[str] = []
        self.foreign: list[str] = []
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        # blob: of the page's own origin is a picture it made itself (Download plot)
        self.page.on("request", lambda r: None if r.url.startswith((origin, "data:",
                                                                    "blob:" + origin))
                     else self.foreign.append(r.url))
        self.page.set_default_timeout(60_000)

    def check(self) -> None:
        assert not self.errors, f"script errors on the page: {self.errors}"
        assert not self.foreign, f"the page asked the network for {self.foreign}"


@pytest.fixture(scope="module")
def tab(browser: Any, explorer: Running) -> Iterator[Tab]:
    """One page for the module's tests that need no fresh load (Plotly.js is parsed once)."""
    t = Tab(browser, explorer.url)
    yield t
    t.ctx.close()


@pytest.fixture
def page(tab: Tab) -> Iterator[Any]:
    """The module's page; the test fails on a script error or a request off the server."""
    yield tab.page
    tab.check()


@pytest.fixture
def fresh_page(browser: Any, explorer: Running, tab: Tab) -> Iterator[Any]:
    """A new page (a link opened anew), in the module's context: the page's state is its
    own (the app keeps nothing but the address), Plotly.js comes from the HTTP cache."""
    t = Tab(browser, explorer.url, tab.ctx)
    yield t.page
    t.page.close()
    t.check()


def _wait_map(pg: Any, grid: int) -> None:
    pg.wait_for_function(f"document.getElementById('maps-title').textContent"
                         f".includes('{grid} × {grid}')")
    pg.wait_for_function("document.getElementById('map-status').hidden")


def _cell_xy(pg: Any, div: str, w_hr: float, w_ar: float) -> tuple[float, float]:
    """Page coordinates of the map cell at (w_hr, w_ar) (Plotly's own axis mapping)."""
    return tuple(pg.evaluate("""([id, x, y]) => {
        const gd = document.getElementById(id);
        const xa = gd._fullLayout.xaxis, ya = gd._fullLayout.yaxis;
        const r = gd.getBoundingClientRect();
        return [r.left + xa._offset + xa.l2p(x), r.top + ya._offset + ya.l2p(y)];
    }""", [div, w_hr, w_ar]))


def _shown_metrics(pg: Any) -> tuple[dict[str, Any], dict[str, str]]:
    cells = pg.eval_on_selector_all(
        "#metrics td[data-key]", "els => els.map(e => [e.dataset.key, e.dataset.value, "
        "e.textContent])")
    return ({k: json.loads(v) for k, v, _ in cells}, {k: t for k, _, t in cells})


def _check_text(key: str, value: Any, text: str) -> None:
    if isinstance(value, bool):
        assert text == ("true" if value else "false"), key
    elif isinstance(value, int | float):
        assert float(text) == pytest.approx(value, rel=SHOWN_RTOL, abs=1e-300), (key, text)
    elif value is None:
        assert text == "—", key


def test_click_a_cell_shows_that_run(page: Any, explorer: Running, cli_json: dict) -> None:
    point = POINTS[0]  # neutral, w_HR = 0.2, w_AR = 0.8: a cell of the 11 x 11 grid
    expected = cli_json[point]
    page.goto(explorer.url + "#mode=neutral&grid=11&solver=exact&plant=linear&policy=fixed")
    _wait_map(page, 11)
    page.mouse.move(1, 1)  # no hover label in the picture
    page.wait_for_timeout(300)  # let the heat maps settle before the picture
    SHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SHOTS / "map.png"))

    x, y = _cell_xy(page, "map-J_coop", 0.2, 0.8)
    page.mouse.click(x, y)
    page.wait_for_function("(document.querySelector('#metrics td[data-key=\"w_ar\"]') || {})"
                           ".textContent === '0.8'")
    page.wait_for_function("document.querySelectorAll('#plot-y .scatterlayer .trace')"
                           ".length >= 3")
    assert page.input_value("#w_hr") == "0.2" and page.input_value("#w_ar") == "0.8"
    shown, text = _shown_metrics(page)
    assert shown == expected  # every key of simulate --json, every digit
    for k, v in expected.items():
        if not isinstance(v, dict | list):
            _check_text(k, v, text[k])
    th = thresholds(load_config())
    cls = interaction_class(0.2, 0.8, **th)
    assert page.text_content("#class-badge") == cls
    rules = page.text_content("#class-rules")  # the classes' definitions, on the page
    assert f"undecided human |w_HR − w_HL| ≤ {th['eps_undecided']:g}" in rules
    assert f"cooperative |w_HR − w_AR| or |w_HL − w_AL| ≤ {th['eps_coop']:g}" in rules
    cert = page.text_content("#cert-badge")
    assert cert == ("certified ✓" if expected["certified"] else "not certified")
    assert "w_hr=0.2" in page.url and "w_ar=0.8" in page.url
    for plot in ("plot-tau", "plot-intent", "plot-w", "plot-cert"):
        assert page.locator(f"#{plot} .scatterlayer .trace").count() >= 1, plot

    # overlay: pin this run, click another cell, both runs are drawn and tabled
    page.click("#pin")
    x, y = _cell_xy(page, "map-J_coop", 0.2, 0.2)
    page.mouse.click(x, y)
    page.wait_for_function("(document.querySelector('#metrics td[data-key=\"w_ar\"]') || {})"
                           ".textContent === '0.2'")
    assert page.locator("#metrics td.pinned").count() == len(expected)
    assert "pin=" + quote("mode=neutral&w_hr=0.2&w_ar=0.8&solver=exact&plant=linear"
                          "&policy=fixed", safe="") in page.url
    page.mouse.move(1, 1)
    page.wait_for_timeout(300)
    page.screenshot(path=str(SHOTS / "run.png"), full_page=True)


def _refused(pg: Any, field: str, value: str, line: str) -> None:
    """Run with ``value`` in input ``field``: the server's line in the red box, the input marked."""
    pg.fill(f"#{field}", value)
    pg.click("#run")
    pg.wait_for_selector("#error:not([hidden])")
    # a panel key goes to the run and to the maps: both requests are refused with the same
    # line, and the banner shows whichever answer came last (the map's names itself)
    assert pg.text_content("#error") in (line, f"map: {line}")
    assert "invalid" in (pg.get_attribute(f"#{field}", "class") or "")


def test_bad_input_shows_its_message(page: Any, explorer: Running) -> None:
    if not page.url.startswith(explorer.url):
        page.goto(explorer.url + "#mode=neutral&grid=6")
    page.wait_for_function("document.getElementById('solver').options.length > 0")
    page.fill("#w_ar", "0.5")
    _refused(page, "w_hr", "2", "w_hr = 2: must lie in [0, 1]")
    page.fill("#w_hr", "0.5")
    page.click("#run")
    page.wait_for_selector("#error", state="hidden")


def test_a_link_reproduces_the_view(fresh_page: Any, explorer: Running) -> None:
    """The address holds the state: mode, grid, the run, its names and the pinned run."""
    page = fresh_page
    page.goto(explorer.url + "#mode=assistive&grid=5&w_hr=1&w_ar=0&solver=ibr&plant=linear"
              "&policy=rule&pin=" + quote("mode=assistive&w_hr=1&w_ar=1&solver=exact"
                                          "&plant=linear&policy=fixed", safe=""))
    _wait_map(page, 5)
    page.wait_for_function("document.querySelectorAll('#metrics td.pinned').length > 0")
    shown, _ = _shown_metrics(page)
    assert (shown["mode"], shown["w_hr"], shown["w_ar"]) == ("assistive", 1.0, 0.0)
    assert (shown["solver"], shown["policy"]) == ("ibr", "rule")
    assert page.input_value("#solver") == "ibr" and page.input_value("#policy") == "rule"
    assert page.locator("#mode-buttons button.active").text_content() == "assistive"
    assert "pin 1: assistive, w_HR 1, w_AR 1, fixed, exact" in page.text_content("#pin-list")


def _run_trace(pg: Any, plot: str) -> dict[str, Any]:
    """The current run's trace of a plot (drawn last): its name and values."""
    return pg.evaluate("""(id) => { const d = document.getElementById(id).data;
        const t = d[d.length - 1]; return { name: t.name, x: t.x, y: t.y }; }""", plot)


def test_picking_the_two_point_driver_reruns_with_it(fresh_page: Any, explorer: Running) -> None:
    """The family select: the run is redone with that driver; caption, legend, plot, link."""
    page = fresh_page
    page.goto(explorer.url + "#mode=neutral&grid=5&w_hr=0.2&w_ar=0.8&solver=exact"
              "&plant=linear&policy=fixed")
    page.wait_for_function("document.getElementById('run-title').textContent"
                           ".includes('game driver')")
    page.click("summary:has-text('Simulated driver')")
    assert page.is_disabled("#p-driver-lag")  # a lag is the two-point driver's only
    game_y = _run_trace(page, "plot-y")["y"]
    page.select_option("#p-driver-model", "two_point")
    page.wait_for_function("document.getElementById('run-title').textContent"
                           ".includes('two-point driver, lag 0.1 s')")
    assert page.is_enabled("#p-driver-lag") and page.is_disabled("#p-driver-intent_noise")
    shown, _ = _shown_metrics(page)
    assert shown["driver"] == "two_point" and (shown["w_hr"], shown["w_ar"]) == (0.2, 0.8)
    two_y = _run_trace(page, "plot-y")["y"]
    assert len(two_y) > 100 and two_y != game_y  # another driver, another path
    legend = page.evaluate("document.getElementById('plot-intent').data.map(t => t.name)")
    assert "θ<sub>H</sub> (two-point driver)" in legend
    assert "driver.model=two_point" in page.url

    # a delay off the game's step: the server's rule (that of --set), not the browser's
    page.click("summary:has-text('Perception and delays')")
    _refused(page, "p-perception-human-delay", "0.03",
             "perception.human.delay = 0.03: must be a whole number of mpc.dt = 0.02")

    # its deviations from the inputs, into the link and the pinned run's key
    page.fill("#p-driver-lag", "0.2")
    page.fill("#p-perception-human-delay", "0.04")
    page.click("#run")
    page.wait_for_selector("#error", state="hidden")
    page.wait_for_function("document.getElementById('run-title').textContent"
                           ".includes('lag 0.2 s, delay 0.04 s')")
    assert "driver.lag=0.2" in page.url and "perception.human.delay=0.04" in page.url
    page.click("#pin")
    assert "pin=" + quote("mode=neutral&w_hr=0.2&w_ar=0.8&solver=exact&plant=linear"
                          "&policy=fixed&driver.lag=0.2&driver.model=two_point"
                          "&perception.human.delay=0.04", safe="") in page.url
    page.select_option("#p-driver-model", "game")
    page.wait_for_function("document.getElementById('run-title').textContent"
                           ".includes('game driver, delay 0.04 s')")
    assert page.is_disabled("#p-driver-lag") and "driver.lag=" not in page.url.split("pin=")[0]
    names = page.evaluate("document.getElementById('plot-y').data.map(t => t.name)")
    assert any(n.startswith("pin 1:") and "two-point driver, lag 0.2 s" in n for n in names)
    assert page.locator("#metrics td.pinned").count() > 0
    assert "two-point driver, lag 0.2 s, delay 0.04 s" in page.text_content("#pin-list")

    # a copied link is that view again: the run's driver and the pinned one
    url = page.url
    again = page.context.new_page()
    again.goto(url)
    again.wait_for_function("document.querySelectorAll('#metrics td.pinned').length > 0")
    assert "game driver, delay 0.04 s" in again.text_content("#run-title")
    assert again.input_value("#p-driver-model") == "game"
    assert again.input_value("#p-perception-human-delay") == "0.04"
    assert _run_trace(again, "plot-y")["y"] == _run_trace(page, "plot-y")["y"]
    again.close()


def _open_neutral_run(page: Any, explorer: Running) -> None:
    """The neutral 11 x 11 map and the run at (0.2, 0.8), drawn."""
    page.goto(explorer.url + "#mode=neutral&grid=11&w_hr=0.2&w_ar=0.8&solver=exact"
              "&plant=linear&policy=fixed")
    _wait_map(page, 11)
    page.wait_for_function("document.getElementById('run-title').textContent"
                           ".includes('neutral') && document.querySelectorAll("
                           "'#plot-y .scatterlayer .trace').length >= 2")


def test_no_control_opens_a_path_off_the_machine(fresh_page: Any, explorer: Running) -> None:
    """Plotly's "Share chart..." uploads to its cloud by default: no plot offers it (the
    configuration of all nine, the buttons of every mode bar), and pressing every button
    of a map's and a run plot's mode bar asks nothing of any other host and opens no
    window (the fixture fails on any request off the server)."""
    page = fresh_page
    _open_neutral_run(page, explorer)
    n_pages = len(page.context.pages)
    plots = page.evaluate("Array.from(document.querySelectorAll('.js-plotly-plot')).map(d => "
                          "[d.id, d._context.showSendToCloud, d._context.plotlyServerURL])")
    assert len(plots) == 9 and all(c is False and url == "" for _, c, url in plots), plots
    titles = page.evaluate("Array.from(document.querySelectorAll('.modebar-btn'))"
                           ".map(b => b.getAttribute('data-title'))")
    assert titles and not [t for t in titles if "share" in t.lower() or "cloud" in t.lower()]
    # every plot has the same configuration (checked above): press every button of a
    # map's mode bar and of a run plot's (each has the other's kinds of buttons)
    for pid in ("map-J_coop", "plot-y"):
        div = page.locator(f"#{pid}")
        div.hover()
        for k in range(div.locator(".modebar-btn").count()):
            btn = div.locator(".modebar-btn").nth(k)
            if (btn.get_attribute("data-title") or "").startswith("Download"):
                with page.expect_download():  # a picture saved here, not sent anywhere
                    btn.click()
            else:
                btn.click()
    assert len(page.context.pages) == n_pages  # no window opened


def test_plotly_does_not_block_the_first_paint(fresh_page: Any, explorer: Running) -> None:
    """Plotly.js (4.8 MB) held back: the controls are there and usable meanwhile; the
    plots draw once it arrives."""
    page = fresh_page
    held: list[Any] = []
    page.route("**/static/plotly.min.js", held.append)
    page.goto(explorer.url + "#mode=neutral&grid=6", wait_until="domcontentloaded")
    page.wait_for_function("document.querySelectorAll('#mode-buttons button').length === 3"
                           " && document.getElementById('solver').options.length > 0")
    assert held and page.evaluate("typeof Plotly") == "undefined"
    assert page.is_visible("#run") and page.is_hidden("#error")
    held[0].continue_()
    page.unroute("**/static/plotly.min.js")
    _wait_map(page, 6)


def test_panels_never_show_what_the_controls_do_not(fresh_page: Any, explorer: Running) -> None:
    """A mode switch marks the old maps out of date and their clicks run nothing until
    the new map arrives; a refused value is shown beside its control, leaves the run
    panel marked and never reaches the address; a superseded run is aborted."""
    page = fresh_page
    _open_neutral_run(page, explorer)
    sims: list[str] = []
    page.on("request", lambda r: sims.append(r.url) if "/api/simulate" in r.url else None)

    held: list[Any] = []
    page.route("**/api/map?mode=active_safety*", held.append)
    page.click("#mode-buttons button[data-value='active_safety']")
    page.fill("#w_hr", "0.25")  # typed while the mode's run is computing: kept when it ends
    page.wait_for_function("document.getElementById('maps-panel').classList.contains('stale')")
    assert "neutral maps" in page.text_content("#maps-stale")
    page.wait_for_function("document.getElementById('run-title').textContent"
                           ".includes('active')")  # the run redone in the new mode
    n = len(sims)
    page.evaluate("""() => { const gd = document.getElementById('map-J_coop');
        gd.emit('plotly_click', { points: [{ x: 0.5, y: 0.5 }] }); }""")
    page.wait_for_timeout(300)
    assert len(sims) == n and page.input_value("#w_hr") == "0.25"  # the old map ran nothing
    held[0].continue_()
    page.unroute("**/api/map?mode=active_safety*")
    page.wait_for_function("!document.getElementById('maps-panel').classList.contains('stale')")
    assert "active safety" in page.text_content("#maps-title")

    # a refused value: beside its control, the panel marked, the address unchanged
    url = page.url
    page.fill("#w_hr", "abc")
    assert "differ" in page.text_content("#run-stale")
    page.click("#run")
    page.wait_for_selector("#w_hr-error:not([hidden])")
    assert page.text_content("#w_hr-error") == "w_hr = 'abc': must be a number"
    assert page.text_content("#error") == "w_hr = 'abc': must be a number"
    assert "Not updated" in page.text_content("#run-stale")
    assert page.evaluate("document.getElementById('run-panel').classList.contains('stale')")
    assert page.url == url and "abc" not in page.url
    page.fill("#w_hr", "0.3")
    page.click("#run")
    page.wait_for_function("!document.getElementById('run-panel').classList.contains('stale')")
    assert page.is_hidden("#w_hr-error") and "w_hr=0.3" in page.url

    # superseded runs: only the last one is shown, the others aborted by the page
    failed: list[str] = []
    page.on("requestfailed", lambda r: failed.append(r.url) if "/api/simulate" in r.url
            else None)
    page.select_option("#plant", "nonlinear")
    for w in ("0.1", "0.2", "0.35"):
        page.fill("#w_hr", w)
        page.click("#run")
    page.wait_for_function("!document.getElementById('run-panel').classList.contains('stale')"
                           " && document.getElementById('run-status').hidden", timeout=120_000)
    shown, _ = _shown_metrics(page)
    assert shown["w_hr"] == 0.35 and shown["plant"] == "nonlinear"
    assert failed  # at least one superseded run was aborted by the page


def test_export_round_trip_and_the_command(fresh_page: Any, explorer: Running, cli: Path
                                           ) -> None:
    """The run's CSV and JSON at every plant step, and the command the page gives: run
    through the console script, its ``simulate --json --series`` is the page's run (every
    metric) and the CSV's columns are its series, to the last digit."""
    import csv
    import io
    import shlex

    from hsc_verify.sim.series import SAMPLE_COLUMNS
    from tests.processes import run_process

    page = fresh_page
    page.goto(explorer.url + "#mode=active_safety&grid=6&w_hr=0.2&w_ar=0.8&solver=exact"
              "&plant=linear&policy=infer&driver.model=two_point&driver.lag=0.2")
    page.wait_for_function("!document.getElementById('run-export').hidden"
                           " && document.getElementById('run-title').textContent"
                           ".includes('two-point')")
    assert "of the 4500 plant steps" in page.text_content("#decimated")  # the plots say so
    command = page.text_content("#run-command")
    assert "--set driver.model=two_point" in command and "--set driver.lag=0.2" in command
    argv = shlex.split(command)
    assert argv[0] == "hsc-verify"
    done = run_process([cli, *argv[1:]], timeout=240)
    assert done.returncode == 0, done.stderr
    ref = json.loads(done.stdout)
    shown, _ = _shown_metrics(page)
    assert {k: v for k, v in ref.items() if k != "series"} == shown

    with page.expect_download() as dl:
        page.click("#export-csv")
    text = Path(dl.value.path()).read_text()
    assert dl.value.suggested_filename.endswith(".csv")
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[0] == [h for _, h in SAMPLE_COLUMNS] and len(rows) == 1 + 4500
    cols = list(zip(*rows[1:], strict=True))
    for (key, _), col in zip(SAMPLE_COLUMNS, cols, strict=True):
        assert [None if v == "" else float(v) for v in col] == ref["series"][key], key

    with page.expect_download() as dl:
        page.click("#export-json")
    full = json.loads(Path(dl.value.path()).read_text())
    # the page's JSON: the command's series, and the belief the command does not give
    assert {k: v for k, v in full["series"].items() if k != "belief"} == ref["series"]
    assert full["series"]["samples"] == 4500 and len(full["series"]["belief"]["mean"]) == 22

    # the map as NetCDF (hsc-verify map's data set): the values the page draws
    _wait_map(page, 6)
    with page.expect_download() as dl:
        page.click("#export-map")
    from hsc_verify.maps.dataset import open_map

    shown_map = page.evaluate("app.mapShown")
    with open_map(dl.value.path()) as ds:
        assert list(ds["mode"].values) == ["active_safety"] and ds.sizes["w_HR"] == 6
        got = ds["J_coop"].sel(mode="active_safety").values.tolist()
        assert got == shown_map["variables"]["J_coop"]
        assert ds["collision"].sel(mode="active_safety").values.tolist() == \
            shown_map["variables"]["collision"]

    # a plot as SVG (the camera button of every plot: a vector figure)
    page.locator("#plot-y").hover()
    with page.expect_download() as dl:
        page.locator("#plot-y .modebar-btn[data-title^='Download']").click()
    assert dl.value.suggested_filename.endswith(".svg")
    assert Path(dl.value.path()).read_text()[:200].lstrip().startswith("<svg")


def test_the_belief_and_the_model_confidence_of_robust(fresh_page: Any, explorer: Running
                                                       ) -> None:
    """robust against the two-point driver: the plot of the belief over w_HR after each
    decision and of the model confidence is that of the policy run through the API (an
    independent run in this process); a fixed run has no such plot."""
    from hsc_verify.adapt.policies import make_policy
    from hsc_verify.api import simulate_json

    page = fresh_page
    page.goto(explorer.url + "#mode=neutral&grid=6&w_hr=0.2&w_ar=0.8&solver=exact"
              "&plant=linear&policy=robust&driver.model=two_point")
    page.wait_for_function("!document.getElementById('plot-belief').hidden && "
                           "(document.getElementById('plot-belief').data || []).length >= 5")
    traces = page.evaluate("document.getElementById('plot-belief').data"
                           ".map(t => [t.name, t.x, t.y])")
    by_name = {n: (x, y) for n, x, y in traces if n}
    cfg = load_config().with_values({"driver.model": "two_point"})
    pol = make_policy("robust", cfg)
    simulate_json(cfg, "neutral", 0.2, 0.8, "exact", "linear", "robust", policy_object=pol)
    ests = pol.belief.estimates
    # to rounding: the server's workers run BLAS on one thread, this process on several
    assert by_name["posterior mean"][1] == pytest.approx([e.mean for e in ests], rel=1e-12)
    assert by_name["model confidence c = P(β = 1)"][1] == pytest.approx(
        [e.confidence for e in ests], rel=1e-9, abs=1e-12)
    assert len(by_name["posterior mean"][0]) == 22 and by_name["posterior mean"][0][0] == 0.4
    page.select_option("#policy", "fixed")
    page.wait_for_function("document.getElementById('plot-belief').hidden")


def test_the_parameter_panel_through_the_address(fresh_page: Any, explorer: Running,
                                                 cli: Path, tmp_path: Path) -> None:
    """Panel keys in a link: the inputs show them, the run is that of ``hsc-verify
    simulate --set ...`` (the page's own command, run through the console script: every
    metric), the maps are of those keys (a disturbance: every point, no mirror) and are
    those of the page's ``hsc-verify map`` command."""
    import shlex

    from tests.processes import run_process

    page = fresh_page
    keys = {"plant.v_x": "15", "perception.automation.delay": "0.1",
            "disturbance.kind": "torque", "disturbance.amplitude": "0.5",
            "disturbance.start": "1", "disturbance.duration": "1"}
    page.goto(explorer.url + "#mode=neutral&grid=5&w_hr=0.2&w_ar=0.8&solver=exact"
              "&plant=linear&policy=fixed&" + "&".join(f"{k}={v}" for k, v in keys.items()))
    page.wait_for_function("!document.getElementById('run-export').hidden")
    _wait_map(page, 5)
    for k, v in keys.items():  # shown, their groups open, marked as changed
        sel = "#p-" + k.replace(".", "-")
        assert page.input_value(sel) == v and page.is_visible(sel), k
    assert page.text_content("#panel-count") == "6 changed"
    command = page.text_content("#run-command")
    assert all(f"--set {k}={v}" in command for k, v in keys.items())
    done = run_process([cli, *shlex.split(command)[1:]], timeout=240)
    assert done.returncode == 0, done.stderr
    ref = json.loads(done.stdout)
    shown, _ = _shown_metrics(page)
    assert {k: v for k, v in ref.items() if k != "series"} == shown
    title = page.text_content("#maps-title")
    assert "25 runs, every point: a road disturbance" in title and "plant.v_x = 15" in title
    m = page.evaluate("app.mapShown")
    assert m["sets"] == keys and m["mirror_symmetry_used"] is False
    # the map's command, through the console script: its NetCDF holds the values drawn
    from hsc_verify.maps.dataset import open_map

    argv = shlex.split(page.text_content("#map-command"))
    assert argv[:2] == ["hsc-verify", "map"] and "--set" in argv
    out = tmp_path / argv[-1]
    done = run_process([cli, *argv[1:-1], str(out)], timeout=240)
    assert done.returncode == 0, done.stderr
    with open_map(out) as ds:
        assert ds["J_coop"].sel(mode="neutral").values.tolist() == m["variables"]["J_coop"]

    # a refused value: beside its field, the address keeps the last good view
    url = page.url
    page.fill("#p-plant-v_x", "0")
    page.click("#run")
    page.wait_for_selector("#p-plant-v_x-error:not([hidden])")
    assert page.text_content("#p-plant-v_x-error") == "plant.v_x = 0: must be > 0"
    assert page.url == url
    # back to the configuration: no key in the address, the maps of the configuration
    page.click("#reset-panel")
    page.wait_for_function("!document.getElementById('maps-title').textContent"
                           ".includes('plant.v_x')")
    # the address holds the last successful run's view: it changes when the rerun ends,
    # which may come after the maps (they are faster on the workers' kept models)
    page.wait_for_function("!location.hash.includes('plant.v_x')")
    assert not any(k in page.url for k in keys) and page.input_value("#p-plant-v_x") == ""


def test_solvers_that_cannot_run_are_disabled_with_their_reason(page: Any,
                                                                explorer: Running) -> None:
    """newton solves only the nonlinear prediction: disabled, saying so; with the
    nonlinear prediction the QP solvers are, and the maps (the exact solver) say why
    they are out of date."""
    _open_neutral_run(page, explorer)
    opts = page.eval_on_selector_all("#solver option", "os => os.map(o => [o.value, "
                                     "o.disabled, o.textContent])")
    by = {v: (d, t) for v, d, t in opts}
    assert by["newton"] == (True, "newton (needs mpc.prediction = nonlinear)")
    assert not by["exact"][0] and not by["ibr"][0]
    page.click("summary:has-text('Scenario')")
    page.select_option("#p-mpc-prediction", "nonlinear")
    page.wait_for_selector("#solver-note:not([hidden])")
    assert page.text_content("#solver-note") == ("exact cannot run with mpc.prediction = "
                                                 "nonlinear: pick one of ibr, cgmres, newton.")
    assert page.is_disabled("#solver option[value='exact']")
    assert page.is_enabled("#solver option[value='newton']")
    assert "Not run: exact cannot run" in page.text_content("#run-stale")
    assert "needs mpc.prediction = linear" in page.text_content("#maps-stale")
    page.select_option("#p-mpc-prediction", "linear")
    page.wait_for_function("!document.getElementById('run-panel').classList.contains('stale')")
    assert page.is_hidden("#solver-note")


def test_all_policies_at_a_cell_pins_and_the_difference_column(page: Any,
                                                               explorer: Running) -> None:
    """One action pins the cell with every other policy; each pin's legend names mode,
    policy, solver and driver; the Δ column is this run minus the chosen pin (recomputed
    here from the runs' own values); a pin removed leaves the address."""
    from hsc_verify.adapt.policies import POLICY_LABELS, POLICY_NAMES

    _open_neutral_run(page, explorer)
    page.click("#pin-policies")
    n = len(POLICY_NAMES) - 1
    page.wait_for_function(f"app.pins.length === {n} && app.pins.every(p => p.data)")
    names = page.evaluate("document.getElementById('plot-y').data.map(t => t.name)")
    pins = [x for x in names if x.startswith("pin ")]
    assert len(pins) == n
    for name in POLICY_NAMES[1:]:
        assert any(f", {POLICY_LABELS[name]}, exact, linear plant, game driver" in x
                   and x.startswith("pin ") and "neutral" in x for x in pins), name
    assert page.locator("#metrics thead th.pin-head").count() == n
    runs = page.evaluate("[app.run.data, app.pins.map(p => p.data)]")
    this, others = runs[0], runs[1]

    def shown_diff() -> float:  # the Δ cell of mean_J_coop, as a number
        text = page.text_content("#metrics tbody tr:has(code.key:text-is('mean_J_coop')) "
                                 "td.diff")
        return float(text.replace("−", "-"))

    assert shown_diff() == pytest.approx(this["mean_J_coop"] - others[0]["mean_J_coop"],
                                         rel=SHOWN_RTOL)
    page.click("#metrics thead th.pin-head button >> nth=3")
    assert "Δ this − pin 4" in page.text_content("#metrics thead th.diff")
    assert shown_diff() == pytest.approx(this["mean_J_coop"] - others[3]["mean_J_coop"],
                                         rel=SHOWN_RTOL)
    assert page.url.count("pin=") == n
    page.mouse.move(1, 1)
    page.wait_for_timeout(300)
    page.screenshot(path=str(SHOTS / "compare.png"), full_page=True)
    page.click("#pin-list li >> nth=0 >> button.pin-remove")
    assert page.url.count("pin=") == n - 1 and page.locator("#pin-list li").count() == n - 1
    page.click("#unpin")
    assert "pin=" not in page.url


def test_a_map_cell_is_chosen_with_the_keyboard(page: Any, explorer: Running) -> None:
    """Tab to a map, arrows move the cell (its values announced), Enter runs it."""
    _open_neutral_run(page, explorer)  # the run at (0.2, 0.8)
    page.focus("#map-J_coop")
    assert "cell w_HR = 0.2, w_AR = 0.8" in page.text_content("#map-cursor")
    for key in ("ArrowRight", "ArrowRight", "ArrowDown"):
        page.keyboard.press(key)
    assert "cell w_HR = 0.4, w_AR = 0.7" in page.text_content("#map-cursor")
    page.keyboard.press("Enter")
    page.wait_for_function("(document.querySelector('#metrics td[data-key=\"w_hr\"]') || {})"
                           ".textContent === '0.4'")
    shown, _ = _shown_metrics(page)
    assert (shown["w_hr"], shown["w_ar"]) == (0.4, 0.7) and "w_hr=0.4" in page.url


def test_the_error_banner_stays_in_view(page: Any, explorer: Running) -> None:
    """Among the controls, still on screen with the page scrolled to its end."""
    _open_neutral_run(page, explorer)
    assert page.locator("aside.controls #error").count() == 1
    page.fill("#w_hr", "2")
    page.click("#run")
    page.wait_for_selector("#error:not([hidden])")
    page.evaluate("window.scrollTo(0, document.body.scrollHeight)")
    page.wait_for_timeout(100)
    top, bottom = page.evaluate("(r => [r.top, r.bottom])(document.getElementById('error')"
                                ".getBoundingClientRect())")
    assert 0 <= top < bottom <= 900
    page.click("#error")
    assert page.is_hidden("#error")
    page.fill("#w_hr", "0.2")
    page.click("#run")
    page.wait_for_function("!document.getElementById('run-panel').classList.contains('stale')")


def test_a_phone_has_no_overflow_and_a_tap_scrolls_to_the_run(browser: Any,
                                                                explorer: Running) -> None:
    """390 x 844 (a phone): nothing wider than the screen; a tap on a map cell runs it
    and brings the run panel into view. The picture is ``phone.png``."""
    ctx = browser.new_context(viewport={"width": 390, "height": 844}, device_scale_factor=1,
                              has_touch=True, is_mobile=True)
    try:
        page = ctx.new_page()
        page.set_default_timeout(60_000)
        page.goto(explorer.url + "#mode=neutral&grid=11&solver=exact&plant=linear&policy=fixed")
        _wait_map(page, 11)
        width = page.evaluate("document.documentElement.scrollWidth")
        assert width <= 390, f"the page is {width} px wide on a 390 px screen"
        page.locator("#map-J_coop").scroll_into_view_if_needed()
        x, y = _cell_xy(page, "map-J_coop", 0.2, 0.8)
        page.mouse.click(x, y)
        page.wait_for_function("(document.querySelector('#metrics td[data-key=\"w_ar\"]') "
                               "|| {}).textContent === '0.8'")
        page.wait_for_function("(t => t >= -1 && t < 120)(document.getElementById("
                               "'run-panel').getBoundingClientRect().top)")  # in view, at the top
        assert page.evaluate("document.documentElement.scrollWidth") <= 390
        page.wait_for_timeout(300)
        page.screenshot(path=str(SHOTS / "phone.png"))
        # no mode bar over a plot's title (it covered them: the titles now sit below it)
        for pid in ("plot-y", "plot-tau", "plot-intent", "plot-w", "plot-cert", "map-J_coop"):
            page.locator(f"#{pid}").scroll_into_view_if_needed()
            page.locator(f"#{pid}").hover()
            bar, title = page.evaluate("""(id) => { const d = document.getElementById(id);
                const r = (e) => { const b = e.getBoundingClientRect();
                    return [b.left, b.top, b.right, b.bottom]; };
                return [r(d.querySelector('.modebar')), r(d.querySelector('.gtitle'))]; }""",
                                       pid)
            overlap = (min(bar[2], title[2]) - max(bar[0], title[0]) > 0
                       and min(bar[3], title[3]) - max(bar[1], title[1]) > 0)
            assert not overlap, (pid, bar, title)
            assert title[2] <= 390, (pid, title)  # and the title is not cut at the edge
        # a refusal: on screen, whole (wrapped, not cut), dismissible
        page.fill("#w_hr", "2")
        page.click("#run")
        page.wait_for_selector("#error:not([hidden])")
        box = page.evaluate("(e => { const b = e.getBoundingClientRect(); return [b.left, "
                            "b.top, b.right, b.bottom, e.scrollWidth <= e.clientWidth]; })"
                            "(document.getElementById('error'))")
        assert 0 <= box[0] and box[2] <= 390 and 0 <= box[1] < box[3] <= 844 and box[4], box
        page.click("#error")
        assert page.is_hidden("#error")
    finally:
        ctx.close()


def test_screenshots_exist() -> None:
    """The committed pictures are there (the first test rewrites them)."""
    for name in ("map.png", "run.png", "phone.png", "compare.png"):
        path = Path(SHOTS / name)
        assert path.is_file() and path.stat().st_size > 20_000, path
