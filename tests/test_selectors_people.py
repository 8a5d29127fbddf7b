"""The terminal and web selectors, end to end: a batch waits, a person answers, the episode moves on."""

from __future__ import annotations

import os
import shutil
import socket
import sys
import threading
import time
import urllib.error
import urllib.parse
import urllib.request
from pathlib import Path

import pexpect
import pytest

from orchestrator.asks import Asks
from orchestrator.fakes import fake_specs
from orchestrator.report import summarize
from tests.selection_helpers import BackgroundBatch

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "artifacts"
pytestmark = [pytest.mark.usefixtures("ray_cluster"), pytest.mark.slow]


def _wait_for_ask(store, batch_id, channel, timeout=60):
    asks = Asks(store)
    deadline = time.time() + timeout
    while time.time() < deadline:
        pending = asks.pending(batch_id, channel)
        if pending:
            return pending[0]
        time.sleep(0.1)
    raise AssertionError("no ask arrived")


def test_terminal_selector_in_a_real_pty(embedded_redis_url, store_factory, work_dir):
    store = store_factory(embedded_redis_url)
    batch = BackgroundBatch(store, fake_specs(1, selector=("terminal", {"timeout_s": 60})), work_dir)
    _wait_for_ask(store, batch.batch_id, "terminal")
    env = {**os.environ, "FETCHCARRY_STORE_PREFIX": store.base}
    child = pexpect.spawn(sys.executable, ["-m", "orchestrator.cli", "answer", batch.batch_id, "--run-dir", work_dir,
                                           "--redis-url", embedded_redis_url], env=env, encoding="utf-8",
                          timeout=60, cwd=str(ROOT))
    try:
        child.expect("bring obj0 to rec0")
        child.expect(r"contact sheet: (\S+\.png)")
        sheet = Path(child.match.group(1))
        child.expect(r"target: index 1-5 or 'none': ")
        child.sendline("7")  # out of range: asked again
        child.expect("not a choice")
        child.sendline("1")
        child.expect(r"receptacle: index 1-5 or 'none': ")
        child.sendline("none")
        child.expect("recorded")
        child.expect(pexpect.EOF)
    finally:
        child.close()
    assert sheet.is_file() and sheet.stat().st_size > 1000
    assert batch.join() == {"failed": 1}
    result = store.result(batch.batch_id, "e000")
    assert result["failure"] == {"phase": "placing", "reason": "no receptacle image selected"}
    selection = result["phases"]["selecting"]["output"]["selection"]
    assert selection["info"]["target_rank"] == 1 and selection["info"]["person_s"] > 0
    summary = summarize(store.results(batch.batch_id), 1)
    assert summary["mean_target_rank_chosen"] == 1 and summary["mean_receptacle_rank_chosen"] is None
    assert summary["mean_person_s"] > 0 and summary["target_in_topk"] == 1.0


def test_terminal_selector_times_out(embedded_redis_url, store_factory, work_dir):
    store = store_factory(embedded_redis_url)
    batch = BackgroundBatch(store, fake_specs(1, selector=("terminal", {"timeout_s": 1})), work_dir)
    assert batch.join() == {"failed": 1}
    failure = store.result(batch.batch_id, "e000")["failure"]
    assert failure["phase"] == "selecting" and "no choice from a person within 1 s" in failure["reason"]


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Server:
    """The web app on uvicorn in a thread, bound to loopback."""

    def __init__(self, store, batch_id):
        import uvicorn

        from orchestrator.web import create_app

        self.port = _free_port()
        self.token = Asks(store).token(batch_id)
        config = uvicorn.Config(create_app(store, batch_id), host="127.0.0.1", port=self.port, log_level="error")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.thread.start()
        while not self.server.started:
            time.sleep(0.05)

    def url(self, path, token=None):
        return f"http://127.0.0.1:{self.port}{path}?token={self.token if token is None else token}"

    def stop(self):
        self.server.should_exit = True
        self.thread.join(10)


def _get(url, data=None):
    try:
        with urllib.request.urlopen(url, data=urllib.parse.urlencode(data).encode() if data else None) as r:
            return r.status, r.read().decode(errors="replace")
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read().decode(errors="replace")


def test_web_page_guards_token_paths_and_repeats(embedded_redis_url, store_factory, work_dir):
    store = store_factory(embedded_redis_url)
    batch = BackgroundBatch(store, fake_specs(1, selector=("web", {"timeout_s": 60})), work_dir)
    ask = _wait_for_ask(store, batch.batch_id, "web")
    server = _Server(store, batch.batch_id)
    b, e = batch.batch_id, ask["episode_id"]
    try:
        assert _get(server.url(f"/b/{b}", token="wrong"))[0] == 403
        assert _get(server.url(f"/b/{b}", token=""))[0] == 403
        assert _get(server.url("/b/other-batch"))[0] == 404
        status, page = _get(server.url(f"/b/{b}"))
        assert status == 200 and "bring obj0 to rec0" in page
        first_image = ask["request"]["rankings"]["target"]["items"][0][0]
        assert _get(server.url(f"/b/{b}/img/{e}/{first_image}"))[0] == 200
        for probe in ("..%2F..%2F..%2Fetc%2Fpasswd", "%2Fetc%2Fpasswd", "nope"):
            assert _get(server.url(f"/b/{b}/img/{e}/{probe}"))[0] == 404
        choose = f"http://127.0.0.1:{server.port}/b/{b}/e/{e}/choose"
        assert _get(choose, {"token": server.token, "target": "/etc/passwd", "receptacle": "none"})[0] == 400
        rec_image = ask["request"]["rankings"]["receptacle"]["items"][0][0]
        form = {"token": server.token, "target": first_image, "receptacle": rec_image}
        assert _get(choose, {**form, "token": "bad"})[0] == 403
        status, page = _get(choose, form)
        assert status == 200 and "Choice recorded" in page
        status, page = _get(choose, form)
        assert status == 200 and "already recorded" in page
        assert _get(choose, {**form, "target": "none"})[0] == 409
        assert batch.join() == {"done": 1}
    finally:
        server.stop()


CHROMIUM = shutil.which("chromium")
CHROMEDRIVER = shutil.which("chromedriver")


@pytest.mark.skipif(not (CHROMIUM and CHROMEDRIVER), reason=(
    "needs Debian's chromium and chromium-driver on PATH, not found: `make setup` installs them with apt-get "
    "when run as root where a package mirror answers (scripts/setup-browser.sh says what it did)"))
def test_web_selector_in_headless_chromium(embedded_redis_url, store_factory, work_dir):
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as ec
    from selenium.webdriver.support.ui import WebDriverWait

    store = store_factory(embedded_redis_url)
    batch = BackgroundBatch(store, fake_specs(1, selector=("web", {"timeout_s": 120})), work_dir)
    ask = _wait_for_ask(store, batch.batch_id, "web")
    server = _Server(store, batch.batch_id)
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--disable-dev-shm-usage", f"--user-data-dir={work_dir}/chrome", "--window-size=1100,900"):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    def find(by, value):
        return WebDriverWait(driver, 20).until(ec.element_to_be_clickable((by, value)))

    try:
        driver.get(server.url(f"/b/{batch.batch_id}"))
        find(By.ID, f"ep-{ask['episode_id']}").click()
        find(By.CSS_SELECTOR, "label[for='target-1']").click()
        find(By.CSS_SELECTOR, "label[for='receptacle-1']").click()
        ARTIFACTS.mkdir(exist_ok=True)
        driver.save_screenshot(str(ARTIFACTS / "web-selector.png"))
        clicked = time.time()
        find(By.ID, "submit").click()
        result = WebDriverWait(driver, 20).until(ec.presence_of_element_located((By.ID, "result")))
        assert "Choice recorded" in result.text, driver.page_source[-500:]
        deadline = time.time() + 30
        while store.phases(batch.batch_id)["e000"] == "selecting" and time.time() < deadline:
            time.sleep(0.05)
        assert time.time() - clicked < 5  # the waiting episode resumed right after the click
    finally:
        driver.quit()
        server.stop()
    assert batch.join() == {"done": 1}
    assert (ARTIFACTS / "web-selector.png").stat().st_size > 5000
    info = store.result(batch.batch_id, "e000")["phases"]["selecting"]["output"]["selection"]["info"]
    assert info["target_rank"] == 1 and info["channel"] == "web"
