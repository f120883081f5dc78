"""The leaderboard page in a real browser (Playwright driving Chromium, headless), opened from ``file://``.

Every page load is watched: a console error, an uncaught exception, a dialog (``alert``) or a request to
anything but a ``file://`` URL fails the test (requests are routed: any other URL is aborted and recorded).

The browser: ``$PLACEBENCH_CHROMIUM``, else the system's (Debian's ``chromium`` package:
``apt-get install -y chromium``), else Playwright's own download (``python -m playwright install chromium``)
where one was made; without any, the tests skip saying so.
"""

from __future__ import annotations

import csv
import io
import os
import shutil
from pathlib import Path

import pytest

from placebench.cli.main import main
from placebench.site.page import GROUP_COLUMNS, INTERVAL_SUFFIXES

playwright_api = pytest.importorskip(
    "playwright.sync_api", reason="Playwright is not installed: pip install playwright (in the [dev] extra)")

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--no-first-run", "--disable-sync"]
HOW_TO_GET_ONE = ("no Chromium found for the browser tests: apt-get install -y chromium (Debian/Ubuntu), or "
                  "python -m playwright install chromium, or set PLACEBENCH_CHROMIUM to a Chromium binary")


def find_chromium(pw) -> str:
    for candidate in (os.environ.get("PLACEBENCH_CHROMIUM"), "/usr/bin/chromium", shutil.which("chromium"),
                      shutil.which("chromium-browser")):
        if candidate and Path(candidate).is_file():
            return candidate
    try:
        bundled = pw.chromium.executable_path  # Playwright's download, when `playwright install` ran
    except Exception:  # any failure means there is none
        bundled = ""
    if bundled and Path(bundled).is_file():
        return bundled
    pytest.skip(HOW_TO_GET_ONE)


@pytest.fixture(scope="module")
def pw():
    with playwright_api.sync_playwright() as p:
        yield p


@pytest.fixture(scope="module")
def launch(pw, tmp_path_factory):
    """``launch(**context_options)``: a fresh Chromium context with its own temporary profile folder."""
    executable = find_chromium(pw)
    contexts = []

    def _launch(**options):
        profile = tmp_path_factory.mktemp("chromium-profile")
        ctx = pw.chromium.launch_persistent_context(str(profile), executable_path=executable, headless=True,
                                                    args=CHROMIUM_ARGS, viewport={"width": 1280, "height": 900},
                                                    **options)
        contexts.append(ctx)
        return ctx

    yield _launch
    for ctx in contexts:
        ctx.close()


@pytest.fixture(scope="module")
def browser(launch):
    return launch()


@pytest.fixture(scope="module")
def site(tmp_path_factory, make_run) -> dict:
    """The page of four runs (see ``runs_dir`` in conftest) and the CSV of the same leaderboard."""
    root = tmp_path_factory.mktemp("browser")
    runs = root / "runs"
    make_run(runs, "good", error_rate=0.05, seed=1, latency_ms=4.0)
    make_run(runs, "bad", error_rate=0.6, seed=2, latency_ms=0.5, ranking_k=5)
    make_run(runs, "<script>alert(1)</script>", error_rate=0.3, seed=3, latency_ms=None)
    make_run(runs, "good", error_rate=0.2, seed=4, latency_ms=2.0, tolerance=5)
    out = root / "board.csv"
    assert main(["leaderboard", str(runs), "--format", "csv", "-o", str(out), "--html", str(root / "site")]) == 0
    header, *records = list(csv.reader(io.StringIO(out.read_text(encoding="utf-8"))))
    return {"url": (root / "site" / "index.html").as_uri(), "header": header,
            "records": [dict(zip(header, r)) for r in records]}


class Watched:
    """A page whose console errors, uncaught errors, dialogs and requests to anything but ``allowed`` (URL
    prefixes; default ``file://``) are recorded."""

    def __init__(self, context, allowed: tuple[str, ...] = ("file://",)) -> None:
        self.allowed = allowed
        self.page = context.new_page()
        self.problems: list[str] = []
        self.requests: list[str] = []
        self.page.on("console", lambda m: m.type == "error" and self.problems.append(f"console: {m.text}"))
        self.page.on("pageerror", lambda e: self.problems.append(f"page error: {e}"))
        self.page.on("dialog", self._dialog)
        self.page.on("request", lambda r: self.requests.append(r.url))
        self.page.route("**/*", self._route)

    def _dialog(self, dialog) -> None:
        self.problems.append(f"dialog: {dialog.type} {dialog.message!r}")
        dialog.dismiss()

    def _route(self, route) -> None:
        if route.request.url.startswith(self.allowed):
            route.continue_()
        else:
            self.problems.append(f"request to {route.request.url}")
            route.abort()

    def open(self, url: str):
        self.page.goto(url, wait_until="load")
        return self.page

    def check(self) -> None:
        outside = [u for u in self.requests if not u.startswith(self.allowed)]
        assert not outside and not self.problems, (outside, self.problems)


@pytest.fixture
def watched(browser):
    w = Watched(browser)
    yield w
    try:
        w.check()
    finally:
        w.page.close()


def column(page, table: str, name: str) -> list[str]:
    """The ``data-value`` of column ``name`` in each row of table ``table`` (a group id), top to bottom."""
    return page.eval_on_selector(f"#{table}-table", """(t, name) => {
        const i = [...t.tHead.rows[0].cells].findIndex(h => h.dataset.column === name);
        return [...t.tBodies].map(b => b.rows[0].cells[i].dataset.value);
    }""", name)


def test_the_page_shows_the_csv_rows_in_the_csv_order(watched, site) -> None:
    page = watched.open(site["url"])
    records = site["records"]
    groups = list(dict.fromkeys(r["group"] for r in records))
    assert page.locator("table.leaderboard").count() == len(groups) == 2
    for k, group in enumerate(groups, start=1):
        expected = [r for r in records if r["group"] == group]
        headers = page.eval_on_selector_all(f"#group-{k}-table > thead > tr > th",
                                            "hs => hs.map(h => h.dataset.column)")
        constant = {c for c in GROUP_COLUMNS if len({r[c] for r in expected}) == 1}  # stated above the table
        bounds = {c for c in site["header"] if c.endswith(INTERVAL_SUFFIXES)
                  and all(c.rsplit("_ci95_", 1)[0] + s in site["header"] for s in INTERVAL_SUFFIXES)}
        assert headers == [c for c in site["header"] if c not in constant and c not in bounds]
        for name in ("localizer", "rank", "max_f1", "step_ms_p50", "run"):
            assert column(page, f"group-{k}", name) == [r[name] for r in expected], (group, name)
    assert page.title() == "placebench leaderboard"


def test_a_header_click_sorts_and_a_second_click_reverses(watched, site) -> None:
    page = watched.open(site["url"])
    table = page.locator("#group-1-table")
    assert table.locator("th[data-column=max_f1]").get_attribute("aria-sort") == "descending"
    latency = table.locator("th[data-column=step_ms_p50]")
    latency.locator("button").click()  # latency: lower is better, so ascending first; undefined last
    assert latency.get_attribute("aria-sort") == "ascending"
    assert table.locator("th[data-column=max_f1]").get_attribute("aria-sort") is None
    assert column(page, "group-1", "step_ms_p50") == ["0.5", "4.0", ""]
    assert column(page, "group-1", "localizer") == ["bad", "good", "<script>alert(1)</script>"]
    assert column(page, "group-1", "rank") == ["1", "2", "3"]
    assert "step_ms_p50, ascending" in table.locator("caption").inner_text()
    latency.locator("button").click()
    assert latency.get_attribute("aria-sort") == "descending"
    assert column(page, "group-1", "step_ms_p50") == ["4.0", "0.5", ""]  # undefined still last
    assert column(page, "group-1", "localizer") == ["good", "bad", "<script>alert(1)</script>"]
    assert column(page, "group-1", "rank") == ["1", "2", "3"]
    rank_text = page.eval_on_selector("#group-1-table", "t => [...t.tBodies].map(b => b.rows[0].cells[0].textContent)")
    assert rank_text == ["1", "2", "3"]
    name = table.locator("th[data-column=localizer]")
    name.locator("button").click()  # text: ascending first
    assert name.get_attribute("aria-sort") == "ascending"
    assert column(page, "group-1", "localizer") == ["<script>alert(1)</script>", "bad", "good"]
    # each row's details travel with it
    folders = page.eval_on_selector("#group-1-table", "t => [...t.tBodies].map(b => b.rows[1].textContent)")
    assert ["run-3" in folders[0], "run-2" in folders[1], "run-1" in folders[2]] == [True, True, True]


def test_a_focused_header_sorts_with_the_enter_key(watched, site) -> None:
    page = watched.open(site["url"])
    header = page.locator("#group-1-table th[data-column=max_f1]")
    values = [float(v) for v in column(page, "group-1", "max_f1")]
    assert values == sorted(values, reverse=True)
    header.locator("button").focus()
    page.keyboard.press("Enter")
    assert header.get_attribute("aria-sort") == "ascending"
    assert [float(v) for v in column(page, "group-1", "max_f1")] == sorted(values)
    page.keyboard.press("Enter")
    assert header.get_attribute("aria-sort") == "descending"


def test_a_row_expands_to_its_details(watched, site) -> None:
    page = watched.open(site["url"])
    body = page.locator("#group-1-table tbody.run").first
    details = body.locator("tr.details")
    assert details.is_hidden()
    toggle = body.locator("button.expand")
    assert toggle.get_attribute("aria-expanded") == "false"
    assert toggle.get_attribute("aria-label") == "details of good"
    toggle.click()
    assert details.is_visible() and toggle.get_attribute("aria-expanded") == "true"
    text = details.inner_text()
    for expected in ("report folder", "run-1", "localizer configuration", "placebench/Synthetic-v0",
                     "placebench version", "machine", "latency (ms)", "network"):
        assert expected in text, expected
    toggle.click()
    assert details.is_hidden()


def test_a_hostile_name_shows_as_text_and_runs_nothing(watched, site) -> None:
    page = watched.open(site["url"])
    cell = page.locator("#group-1-table th[scope=row][data-value='<script>alert(1)</script>']")
    assert cell.count() == 1 and "<script>alert(1)</script>" in cell.inner_text()
    assert page.eval_on_selector_all("script", "s => s.map(x => x.getAttribute('src'))") == ["assets/leaderboard.js"]
    # no dialog: the watcher fails the test on any


def test_without_javascript_the_tables_and_details_are_all_there(launch, site) -> None:
    w = Watched(launch(java_script_enabled=False))
    page = w.open(site["url"])
    assert page.locator("table.leaderboard tbody.run").count() == len(site["records"])
    assert page.locator("button").count() == 0
    assert page.locator("#group-1-table tr.details").first.is_visible()
    assert "run-1" in page.locator("#group-1-table tr.details").first.inner_text()
    w.check()


def test_from_a_static_server_too(browser, site) -> None:
    """Served over HTTP (Python's http.server on 127.0.0.1) the page works the same and asks for nothing the
    folder lacks (a browser asks a server for /favicon.ico unless the page names an icon)."""
    import functools
    import http.server
    import threading

    missing: list[str] = []

    class Handler(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args) -> None:
            pass

        def send_error(self, code, *args, **kwargs):
            missing.append(f"{code} {self.path}")
            return super().send_error(code, *args, **kwargs)

    folder = Path(site["url"].removeprefix("file://")).parent
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(Handler, directory=str(folder)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    base = f"http://127.0.0.1:{server.server_address[1]}/"
    try:
        w = Watched(browser, allowed=(base,))
        with w.page.expect_request(lambda r: "favicon" in r.url, timeout=10_000) as icon:
            page = w.open(base)
        assert icon.value.url == base + "assets/favicon.svg"
        page.locator("#group-1-table th[data-column=auprc] button").click()
        assert page.locator("#group-1-table th[data-column=auprc]").get_attribute("aria-sort") == "descending"
        for img in page.locator("img").all():
            img.scroll_into_view_if_needed()
        page.wait_for_function("[...document.images].every(i => i.complete && i.naturalWidth > 0)")
        w.check()
        w.page.close()
    finally:
        server.shutdown()
        server.server_close()
    assert not missing


def test_the_watcher_catches_a_request_to_another_host(watched, tmp_path: Path) -> None:
    """The network check is real: a page that loads an image from elsewhere is caught."""
    bad = tmp_path / "bad.html"
    bad.write_text('<!DOCTYPE html><html><body><img src="http://example.invalid/x.png"></body></html>')
    watched.open(bad.as_uri())
    assert any("example.invalid" in p for p in watched.problems)
    watched.problems.clear()
    watched.requests.clear()


def test_screenshot(watched, site, tmp_path: Path) -> None:
    """Saved under the test's tmp folder (the artifact); ``PLACEBENCH_SCREENSHOT=path`` saves it there too."""
    page = watched.open(site["url"])
    page.locator("#group-1-table tbody.run button.expand").first.click()
    for img in page.locator("img").all():  # the figures load lazily: bring each into view
        img.scroll_into_view_if_needed()
    page.wait_for_function("[...document.images].every(i => i.complete && i.naturalWidth > 0)")
    page.evaluate("window.scrollTo(0, 0)")
    shot = tmp_path / "leaderboard_html.png"
    page.screenshot(path=str(shot), full_page=True)
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    extra = os.environ.get("PLACEBENCH_SCREENSHOT")
    if extra:
        shutil.copyfile(shot, extra)
    print(f"screenshot: {shot}")


def test_without_a_browser_the_tests_skip_saying_how_to_get_one(monkeypatch: pytest.MonkeyPatch) -> None:
    class NoDownload:
        class chromium:  # the attribute Playwright's object has
            executable_path = "/nonexistent/chrome"

    monkeypatch.delenv("PLACEBENCH_CHROMIUM", raising=False)
    monkeypatch.setattr(shutil, "which", lambda name: None)
    real_is_file = Path.is_file
    monkeypatch.setattr(Path, "is_file", lambda p: False if "chrom" in str(p) else real_is_file(p))
    with pytest.raises(pytest.skip.Exception, match=r"apt-get install -y chromium.*playwright install chromium"):
        find_chromium(NoDownload())
    monkeypatch.setenv("PLACEBENCH_CHROMIUM", __file__)  # an existing file named by the variable wins
    monkeypatch.setattr(Path, "is_file", real_is_file)
    assert find_chromium(NoDownload()) == __file__
