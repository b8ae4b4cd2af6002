"""The operator's page in a real browser (Debian's chromium, driven by Playwright) against a real
``slipkb serve`` with tokens and real ``slipkb worker`` processes on simulated robots.

Every test checks that the browser logged no error and asked no host but the service. Each
view's screenshot is written to ``$SLIPKB_SCREENSHOTS`` (default ``build/screenshots``).
Without chromium the module is skipped, unless ``SLIPKB_BROWSER=required`` (``.ci/run`` sets
it, after installing chromium), where a missing browser fails.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from kb_fixtures import copy_kb
from processes import Service, SlipkbProcess, wait_for
from slipkb.clients.planner import PlannerClient
from slipkb.service.access import new_token, write_tokens

pytestmark = [pytest.mark.e2e, pytest.mark.browser, pytest.mark.xdist_group("browser")]

playwright_api = pytest.importorskip("playwright.sync_api")

#: Chromium as root in a container: no sandbox; no background requests to Google's hosts
#: (this machine's network refuses them, and a test must see no request but the service's).
CHROMIUM_ARGS = [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--disable-default-apps", "--disable-extensions",
]
SCREENSHOTS = Path(os.environ.get("SLIPKB_SCREENSHOTS", "build/screenshots"))
ROLES = {"admin": ["admin"], "editor": ["edit"], "reader": ["read"], "planner": ["plan"],
         "worker": ["worker"]}


def chromium() -> str:
    path = os.environ.get("SLIPKB_CHROMIUM") or shutil.which("chromium")
    if path is None:
        if os.environ.get("SLIPKB_BROWSER") == "required":
            pytest.fail("chromium is not installed (apt-get install chromium), and "
                        "SLIPKB_BROWSER=required")
        pytest.skip("no chromium on this machine (apt-get install chromium)")
    return path


@dataclass
class Stack:
    service: Service
    secrets: dict[str, str]
    workers: list[SlipkbProcess] = field(default_factory=list)
    root: Path = Path()

    def planner(self, who: str = "admin") -> PlannerClient:
        # An edit answers once the gate has checked it (its budget: 30 s in the sandbox).
        return PlannerClient(self.service.url, token=self.secrets[who], timeout=60.0)

    def worker(self, robot: str, script: str, duration: float) -> SlipkbProcess:
        proc = SlipkbProcess(
            ["worker", "--robot", robot, "--source", f"sim:{script}", "--service",
             self.service.url, "--token", self.secrets["worker"], "--duration", str(duration)],
            self.root / f"worker-{robot}-{len(self.workers)}.log",
        )
        self.workers.append(proc)
        proc.start()
        return proc


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    root = tmp_path_factory.mktemp("page")
    records, secrets = [], {}
    for who, roles in ROLES.items():
        record, secret = new_token(who, roles)
        records.append(record)
        secrets[who] = secret
    write_tokens(root / "tokens.json", records)
    service = Service(root / "serve.log", "--kb", str(copy_kb(root)), "--tokens",
                      str(root / "tokens.json"))
    with service:
        # The page is what these tests are about: HermiT's check of each edit (tested with the
        # gate) took more than the sandbox's 30 s beside the rest of the suite on 2 cores.
        with pytest.MonkeyPatch.context() as env:
            env.setenv("SLIPKB_OWL_CHECK", "false")  # read by the child at its start only
            service.start()
        result = Stack(service, secrets, root=root)
        with result.planner() as planner:
            planner.set_task("cob3", "carry")
            planner.set_task("cob4", "carry")
        # cob4 holds still for ever (motion hold: the rank test's context); cob3 drives about.
        result.worker("cob4", "hold", 900)
        result.worker("cob3", "carry", 900)
        with result.planner() as planner:
            wait_for("both workers to acknowledge a decision", lambda: all(
                _acknowledged(planner, r) for r in ("cob3", "cob4")), timeout=60)
            wait_for("cob4 to hold", lambda: planner.robot("cob4").motion == "hold",
                     timeout=60)
        try:
            yield result
        finally:
            for proc in result.workers:
                proc.stop()


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    path = chromium()
    with playwright_api.sync_playwright() as pw:
        instance = pw.chromium.launch(executable_path=path, args=CHROMIUM_ARGS)
        try:
            yield instance
        finally:
            instance.close()


@dataclass
class Tab:
    """A page of its own browser context (its own sessionStorage), and what it logged."""

    page: Any
    base: str
    errors: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)

    def open(self, route: str) -> None:
        self.page.goto(f"{self.base}/#{route}")

    def sign_in(self, secret: str) -> None:
        self.page.fill("#token-input", secret)
        self.page.click("#signin-button")
        self.page.wait_for_selector("#signin-state >> text=signed in as")

    def shot(self, name: str, selector: str | None = None) -> None:
        """The window (or the element ``selector``) as ``SCREENSHOTS/name.png``."""
        SCREENSHOTS.mkdir(parents=True, exist_ok=True)
        path = str(SCREENSHOTS / f"{name}.png")
        if selector is None:
            self.page.screenshot(path=path)
        else:
            self.page.locator(selector).screenshot(path=path)

    def expected_refusal(self, status: int) -> None:
        """Chromium logs every refused request as a console error; this test provoked one
        with ``status`` on purpose, so that line is the test's, not the page's."""
        line = ("console error: Failed to load resource: the server responded with a status "
                f"of {status}")
        self.errors[:] = [e for e in self.errors if not e.startswith(line)]

    def assert_clean(self) -> None:
        """No error in the console or the page, and no request to any other host."""
        assert self.errors == [], self.errors
        foreign = [url for url in self.requests
                   if not url.startswith(self.base) and not url.startswith("data:")]
        assert foreign == [], foreign


@pytest.fixture
def tab(browser: Any, stack: Stack) -> Iterator[Tab]:
    context = browser.new_context(viewport={"width": 1280, "height": 800})
    page = context.new_page()
    result = Tab(page, stack.service.url)
    page.on("console", lambda m: result.errors.append(f"console {m.type}: {m.text}")
            if m.type == "error" else None)
    page.on("pageerror", lambda e: result.errors.append(f"page error: {e}"))
    page.on("request", lambda r: result.requests.append(r.url))
    try:
        yield result
    finally:
        context.close()


def _acknowledged(planner: PlannerClient, robot: str) -> str | None:
    """The detector the robot's worker acknowledged running (None: none yet)."""
    ack = planner.robot(robot).acknowledged
    return ack.detector if ack is not None else None


def _text(tab: Tab, selector: str) -> str:
    return str(tab.page.locator(selector).first.inner_text()).strip()


# --- the tests ----------------------------------------------------------------------------------


def test_the_fleet_view_lists_the_robots_and_shows_a_change_within_a_second(
    tab: Tab, stack: Stack,
) -> None:
    tab.open("/fleet")
    tab.sign_in(stack.secrets["reader"])
    tab.page.wait_for_selector('#fleet-table tr[data-robot="cob4"]')
    tab.page.wait_for_selector('#fleet-table tr[data-robot="cob3"]')
    assert _text(tab, 'tr[data-robot="cob4"] [data-col="task"]') == "carry"
    tab.page.evaluate("window.__sameDocument = true")  # gone if the page reloads
    with stack.planner("planner") as planner:
        planner.set_task("cob4", "pick")
        changed = time.monotonic()
        tab.page.wait_for_function(
            """() => document.querySelector('tr[data-robot="cob4"] [data-col="task"]')
                      ?.textContent.trim() === 'pick'""", timeout=5000)
        seen = time.monotonic() - changed
        # The bound for a live update; the page has no polling, only the event stream.
        assert seen < 1.0, f"the change took {seen:.2f} s to show"
        planner.set_task("cob4", "carry")
    tab.page.wait_for_function(
        """() => document.querySelector('tr[data-robot="cob4"] [data-col="task"]')
                  ?.textContent.trim() === 'carry'""", timeout=5000)
    assert tab.page.evaluate("window.__sameDocument") is True
    assert "connected" in _text(tab, 'tr[data-robot="cob4"] [data-col="worker"]')
    tab.shot("fleet")
    tab.page.set_viewport_size({"width": 800, "height": 1280})  # a tablet held upright
    tab.shot("fleet-tablet")
    tab.assert_clean()


def test_the_robot_view_shows_a_slip_the_worker_raised_and_its_signal(
    tab: Tab, stack: Stack,
) -> None:
    with stack.planner() as planner:
        planner.set_task("cob5", "carry")
    tab.open("/robot/cob5")
    tab.sign_in(stack.secrets["reader"])
    tab.page.wait_for_selector('#robot-view[data-robot="cob5"]')
    # The simulated carry slips about 3 s into the run: started now, while the page watches.
    stack.worker("cob5", "carry", 12)
    tab.page.wait_for_selector("#robot-events li.event-slip", timeout=30_000)
    slip = _text(tab, "#robot-events li.event-slip")
    assert "slip" in slip and "_slip_detector" in slip
    detector = _text(tab, "#decision-detector")
    assert detector.endswith("_slip_detector")
    candidates = tab.page.locator("#explanation li[data-candidate]")
    assert candidates.count() >= 4  # every detector and controller, with why it lost
    rejected = tab.page.locator("#explanation li.rejected").first.inner_text()
    assert "rank" in rejected or "no rank" in rejected or "cannot" in rejected
    # A read token sees no planner controls.
    assert tab.page.locator("#task-set").count() == 0
    tab.page.wait_for_timeout(1500)  # the slip and what followed it on the timeline
    tab.shot("robot")
    tab.shot("robot-timeline", "#timeline >> xpath=..")
    tab.assert_clean()


def test_a_rank_change_from_the_page_switches_the_worker_and_a_rollback_switches_it_back(
    tab: Tab, stack: Stack,
) -> None:
    with stack.planner() as planner:
        # The earlier tests changed cob4's task and back: its worker may still be acking.
        wait_for("cob4 to hold, carrying, with the force detector acknowledged", lambda: (
            planner.robot("cob4").motion == "hold" and planner.robot("cob4").task == "carry"
            and _acknowledged(planner, "cob4") == "force_slip_detector"), timeout=30)
        revision = planner.kb().kb_revision
    tab.open("/kb")
    tab.sign_in(stack.secrets["editor"])
    tab.page.wait_for_selector('#rank-detectors td[data-detector="tactile_slip_detector"]'
                               '[data-motion="hold"]')
    tab.shot("kb")
    tab.shot("kb-detectors", "#detectors")
    tab.page.click("#edit-toggle")
    # Ranks in a context stay distinct: tactile first for hold, the others after it.
    for detector, rank in (("tactile_slip_detector", "1"), ("force_slip_detector", "2"),
                           ("combined_slip_detector", "3")):
        tab.page.fill(f'input.rank-input[data-detector="{detector}"][data-motion="hold"]', rank)
    tab.page.fill("#edit-message", "tactile first while holding (from the page)")
    tab.page.click("#edit-preview")
    tab.page.wait_for_selector('#impact li[data-robot="cob4"]', timeout=30_000)
    impact = _text(tab, '#impact li[data-robot="cob4"]')
    assert "force_slip_detector" in impact and "tactile_slip_detector" in impact
    tab.shot("kb-impact")
    tab.page.click("#edit-apply")
    tab.page.wait_for_selector(f"#edit-status >> text=revision {revision + 1}",
                               timeout=60_000)
    with stack.planner() as planner:
        wait_for("cob4's worker to run the tactile detector", lambda: (
            _acknowledged(planner, "cob4") == "tactile_slip_detector"), timeout=20)
        assert planner.kb().revision.author == "editor"  # the token's subject
    # Roll back to the revision before the change, from the page.
    tab.page.wait_for_selector(f'button.rollback[data-revision="{revision}"]', timeout=20_000)
    tab.page.click(f'button.rollback[data-revision="{revision}"]')
    confirm = tab.page.locator("#rollback-confirm")
    if confirm.count():
        confirm.click()
    tab.page.wait_for_selector(f"#edit-status >> text=revision {revision + 2}",
                               timeout=60_000)
    with stack.planner() as planner:
        wait_for("cob4's worker to run the force detector again", lambda: (
            _acknowledged(planner, "cob4") == "force_slip_detector"), timeout=20)
    tab.assert_clean()


def test_a_stale_revision_is_shown_not_overwritten(tab: Tab, stack: Stack) -> None:
    tab.open("/kb")
    tab.sign_in(stack.secrets["admin"])
    tab.page.wait_for_selector("#edit-toggle")
    tab.page.click("#edit-toggle")
    tab.page.fill('input.rank-input[data-controller="force_minimising_controller"]'
                  '[data-task="carry"]', "3")
    # Someone else edits first (through the API, as another tool would).
    with stack.planner("admin") as planner:
        kb = planner.kb()
        head = kb.kb_revision
        planner.change([{"op": "set_parameter", "component": "force_minimising_controller",
                         "name": "gain", "value": 0.6}], etag=kb.etag,
                       message="someone else's edit")
    tab.page.fill("#edit-message", "mine")
    tab.page.click("#edit-preview")
    tab.page.wait_for_selector("#edit-status >> text=stale", timeout=30_000)
    with stack.planner() as planner:
        assert planner.kb().kb_revision == head + 1  # theirs, not mine
    tab.expected_refusal(412)
    tab.assert_clean()


def test_a_read_only_token_sees_no_edit_controls_and_a_forged_edit_gets_403(
    tab: Tab, stack: Stack,
) -> None:
    tab.open("/kb")
    tab.sign_in(stack.secrets["reader"])
    tab.page.wait_for_selector('#rank-detectors td[data-detector]')
    tab.page.wait_for_selector("#revisions li[data-revision]")
    for control in ("#edit-toggle", "button.rollback", "#strategy-select", "#edit-apply"):
        assert tab.page.locator(control).count() == 0, control
    # The page's own token, sent by hand: the service refuses what the page would not offer.
    status = tab.page.evaluate("""async () => {
        const kb = await fetch('/v1/kb', {headers: {Authorization:
            'Bearer ' + sessionStorage.getItem('slipkb.token')}});
        const answer = await fetch('/v1/kb/changes?message=forged', {method: 'POST',
            headers: {Authorization: 'Bearer ' + sessionStorage.getItem('slipkb.token'),
                      'Content-Type': 'application/json', 'If-Match': kb.headers.get('ETag')},
            body: JSON.stringify({changes: [{op: 'set_detector_rank',
                detector: 'tactile_slip_detector', motion: 'hold', rank: 9}]})});
        return [answer.status, (await answer.json()).detail];
    }""")
    assert status[0] == 403 and "needs role edit" in status[1]
    tab.expected_refusal(403)
    tab.assert_clean()


def test_without_a_token_the_page_asks_for_one_and_shows_no_data(tab: Tab) -> None:
    tab.open("/fleet")
    tab.page.wait_for_selector("#signin-state >> text=a token is needed")
    assert tab.page.locator('#fleet-table tr[data-robot]').count() == 0
    tab.page.keyboard.press("Tab")  # keyboard: the first stop is a real control
    focused = tab.page.evaluate("document.activeElement.tagName")
    assert focused in ("A", "BUTTON", "INPUT", "SELECT")
    tab.assert_clean()


def test_an_admin_switches_the_strategy_from_the_page(tab: Tab, stack: Stack) -> None:
    tab.open("/kb")
    tab.sign_in(stack.secrets["admin"])
    tab.page.wait_for_selector("#strategy-select")
    tab.page.select_option("#strategy-select", "expected_cost")
    tab.page.click("#strategy-set")
    with stack.planner() as planner:
        wait_for("the strategy to change", lambda: planner.strategies().current
                 == "expected_cost", timeout=20)
        planner.set_strategy("ranked")
    tab.assert_clean()


def test_the_shipped_page_needs_no_build_and_loads_nothing_from_elsewhere() -> None:
    page = Path(__file__).parents[1] / "service/http/page"
    names = sorted(p.name for p in page.iterdir())
    assert "index.html" in names and "app.js" in names
    for path in page.iterdir():
        text = path.read_text()
        assert "import(" not in text or "http" not in text
        for line in text.splitlines():
            if "http://" in line or "https://" in line:
                # Only XML namespaces (SVG), which are names, not requests.
                assert "www.w3.org" in line, f"{path.name}: {line.strip()}"
    json.dumps(names)
