"""The browser master in a real browser: Debian's Chromium, headless, driven by Playwright.

Each test starts a real pair of daemons (a simulated slave, a master with ``--http``, an
injected delay each way), opens the page, acts on it as a person does (a mouse drag across
the middle of the page, the space bar for the clutch), stops the daemons and reads what
their traces say.  Times are compared on CLOCK_MONOTONIC, the daemons' and this process's.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest

from daemons import ROOT, free_udp_port, read_csv, start

pytestmark = pytest.mark.integration

VENDOR = ROOT / "common" / "runtime" / "web" / "vendor" / "three.module.js"
DELAY_MS = 100  # injected on each daemon's sends: 100 ms each way
FIGURE = ROOT / "docs" / "figures" / "browser.png"


def chromium() -> str | None:
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    return None


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install -e '.[test]')")
    exe = chromium()
    if exe is None:
        pytest.skip("no chromium on this machine (make chromium installs Debian's; Playwright downloads none)")
    if not VENDOR.exists():  # the page's three.js, vendored by the install
        subprocess.run(["make", "-s", "web"], cwd=ROOT, check=False)
    assert VENDOR.exists(), "three.js is not vendored into common/runtime/web/vendor: run make web (needs npm)"
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe)
        yield b
        b.close()


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Pair:
    """A simulated slave and a browser master, as processes, recording their traces."""

    def __init__(self, out: Path, *master_args: str, slave_args: tuple = ()) -> None:
        self.out = out
        mport, sport = free_udp_port(), free_udp_port()
        self.port = free_tcp_port()
        self.url = f"http://127.0.0.1:{self.port}/"
        # the watchdog and the age check wide: these tests are about the page, and a machine shared
        # with other work may hold a daemon for longer than the default 25 ms (the link's own
        # faults are tests/test_faults.py's)
        common = ("--delay-ms", str(DELAY_MS), "--rt-priority", "0", "--link-timeout-ms", "300",
                  "--max-age-ms", "1000")
        self.slave = start("slave", out, mport, sport, *common, *slave_args)
        self.master = start("master", out, mport, sport, "--config", "config/master.yaml",
                            "--http", f"127.0.0.1:{self.port}", "--status-file", str(out / "master.status"),
                            *common, *master_args)
        deadline = time.monotonic() + 20
        while "browser page at" not in (out / "master.log").read_text():
            assert self.master.poll() is None, (out / "master.log").read_text()
            assert time.monotonic() < deadline, "the master never served its page"
            time.sleep(0.05)

    def stop(self) -> tuple[dict, dict]:
        for p in (self.master, self.slave):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in (self.master, self.slave):
            assert p.wait(20) == 0, (self.out / "master.log").read_text()[-3000:]
        m, s = (read_csv(self.out / f"{r}.csv") for r in ("master", "slave"))
        return ({n: [r[i] for r in m[1]] for i, n in enumerate(m[0])},
                {n: [r[i] for r in s[1]] for i, n in enumerate(s[0])})

    def logs(self) -> str:
        """What the daemons said beyond their status lines (for a failing assertion)."""
        return "\n".join(f"--- {r}:\n" + "\n".join(line for line in (self.out / f"{r}.log").read_text().splitlines()
                                                   if " INFO rate " not in line)[-3000:] for r in ("master", "slave"))

    def kill(self) -> None:
        for p in (self.master, self.slave):
            if p.poll() is None:
                p.kill()
                p.wait()


@pytest.fixture
def pair(tmp_path):
    made = []

    def make(*args, slave_args=()):
        made.append(Pair(tmp_path, *args, slave_args=slave_args))
        return made[-1]
    yield make
    for p in made:
        p.kill()


def open_page(browser, url):
    page = browser.new_page(viewport={"width": 1280, "height": 720})
    problems = []
    page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.goto(url)
    page.wait_for_function("document.getElementById('link').textContent === 'up'", timeout=20000)
    page.wait_for_function("document.getElementById('role').textContent.includes('drives')", timeout=15000)
    return page, problems


def drag(page, dx: float, dy: float = 0.0) -> float:
    """A mouse drag from the middle of the page; returns the monotonic time it ended."""
    w, h = page.viewport_size["width"], page.viewport_size["height"]
    page.mouse.move(w / 2, h / 2)
    page.mouse.down()
    page.mouse.move(w / 2 + dx, h / 2 + dy, steps=12)
    page.mouse.up()
    return time.monotonic()


def at(trace: dict, prefix: str, t: float) -> list[float]:
    """The joints of ``prefix`` (q_m, q_s) at the first row at or after time t."""
    ts = trace["t"]
    i = next(k for k, v in enumerate(ts) if v >= t)
    return [trace[f"{prefix}{j}"][i] for j in (1, 2, 3)]


def first_departure(trace: dict, prefix: str, t0: float, q0: list[float], by: float) -> float:
    for k, t in enumerate(trace["t"]):
        if t >= t0 and max(abs(trace[f"{prefix}{j}"][k] - q0[j - 1]) for j in (1, 2, 3)) > by:
            return t
    raise AssertionError(f"{prefix} never moved by {by} rad")


def test_the_page_loads_and_a_drag_moves_the_master_and_the_slave_follows_after_the_delay(browser, pair, tmp_path):
    p = pair()
    page, problems = open_page(browser, p.url)
    page.wait_for_timeout(500)  # the pair at rest
    t_start = time.monotonic()
    t_end = drag(page, 200)
    page.wait_for_timeout(1500)
    page.screenshot(path=str(tmp_path / "browser.png"))
    page.close()
    m, s = p.stop()
    assert not problems, problems
    q0 = at(m, "q_m", t_start)
    moved = [abs(a - b) for a, b in zip(at(m, "q_m", t_end + 1.0), q0)]
    assert max(moved) >= 0.1, f"the drag moved the master by {moved} rad"
    qm, qs = at(m, "q_m", t_end + 1.0), at(s, "q_s", t_end + 1.0)
    assert max(abs(a - b) for a, b in zip(qm, qs)) < 0.05, (qm, qs, p.logs())
    # the slave moves after the master, by the injected delay (master -> slave) or more
    tm = first_departure(m, "q_m", t_start, q0, 0.02)
    ts = first_departure(s, "q_s", t_start, at(s, "q_s", t_start), 0.02)
    assert DELAY_MS / 1000.0 <= ts - tm < DELAY_MS / 1000.0 + 0.3, (tm, ts, p.logs())
    assert (tmp_path / "browser.png").stat().st_size > 10000


def test_the_clutch_keeps_the_offset_and_the_slave_never_jumps(browser, pair):
    p = pair()
    page, problems = open_page(browser, p.url)
    drag(page, 120)
    page.wait_for_timeout(1200)
    page.keyboard.down("Space")  # the clutch in: the slave holds, the master moves freely
    page.wait_for_function("document.getElementById('clutch').textContent.startsWith('CLUTCHED')", timeout=15000)
    t_in = time.monotonic()
    drag(page, -220)
    page.wait_for_timeout(1200)
    t_out = time.monotonic()
    page.keyboard.up("Space")  # released: the offset is kept
    page.wait_for_function("document.getElementById('clutch').textContent === 'engaged'", timeout=15000)
    page.wait_for_timeout(1500)
    t_after = time.monotonic()
    page.close()
    m, s = p.stop()
    assert not problems, problems
    device = lambda t: [q + o for q, o in zip(at(m, "q_m", t), [m[f"clutch_offset{j}"][next(
        k for k, v in enumerate(m["t"]) if v >= t)] for j in (1, 2, 3)])]
    # while clutched the device moved, the slave held
    moved = max(abs(a - b) for a, b in zip(device(t_out), device(t_in)))
    assert moved > 0.1, f"the master moved {moved} rad while clutched"
    # the core was handed one pose throughout, and the slave holds it (it tracks that pose: a
    # slave still on its way when the clutch went in arrives there and stays)
    rows = [k for k, t in enumerate(m["t"]) if t_in <= t <= t_out]
    held = {tuple(m[f"q_m{j}"][k] for j in (1, 2, 3)) for k in rows}
    assert len(held) == 1, f"the core's pose changed while clutched: {sorted(held)[:3]}"
    gap = max(abs(a - b) for a, b in zip(at(s, "q_s", t_out), next(iter(held))))
    assert gap < 0.05, (f"the slave is {gap} rad from the held pose", p.logs())
    assert 1 in m["clutch"] and m["clutch"][-1] == 0
    # after the release: no jump of the slave, and the offset the clutch made is kept
    k_out = next(k for k, v in enumerate(s["t"]) if v >= t_out)
    k_end = next(k for k, v in enumerate(s["t"]) if v >= t_after)
    jump = max(abs(s[f"q_s{j}"][k] - s[f"q_s{j}"][k_out]) for j in (1, 2, 3) for k in range(k_out, k_end))
    assert jump < 0.03, f"the slave moved {jump} rad after the release"
    off = [m[f"clutch_offset{j}"][-1] for j in (1, 2, 3)]
    assert max(abs(v) for v in off) > 0.1
    gap = [d - q for d, q in zip(device(t_after), at(s, "q_s", t_after))]
    assert max(abs(g - o) for g, o in zip(gap, off)) < 0.05, (gap, off)
    # the feedback came back smoothly: the gain ramps from 0 after the release
    gains = [g for t, g in zip(m["t"], m["feedback_gain"]) if t_out <= t <= t_after]
    assert min(gains) == 0.0 and gains[-1] == 1.0 and any(0.2 < g < 0.8 for g in gains)


def test_several_tabs_one_drives_the_others_watch_and_a_closed_driver_lets_go(browser, pair):
    p = pair()
    driver, problems = open_page(browser, p.url)
    watcher = browser.new_page(viewport={"width": 1280, "height": 720})
    watcher.goto(p.url)
    watcher.wait_for_function("document.getElementById('role').textContent.startsWith('watching')", timeout=20000)
    before = watcher.evaluate("document.getElementById('qm').textContent")
    drag(watcher, 200)  # a watcher's drag moves nothing
    watcher.wait_for_timeout(800)
    assert watcher.evaluate("document.getElementById('qm').textContent") == before
    assert "watches" in watcher.evaluate("document.getElementById('note').textContent")
    drag(driver, 150)
    driver.wait_for_timeout(300)
    driver.close()  # mid-motion: the hand lets go, the master and the slave hold
    watcher.wait_for_function("document.getElementById('role').textContent.includes('drives')", timeout=15000)
    t_closed = time.monotonic()
    watcher.wait_for_timeout(1500)
    watcher.close()
    m, s = p.stop()
    assert not problems, problems
    late = [abs(a - b) for a, b in zip(at(m, "q_m", t_closed + 1.4), at(m, "q_m", t_closed + 0.8))]
    assert max(late) < 0.02, f"the master still moved {late} rad after its page closed"
    import json
    summary = json.loads((p.out / "master.json").read_text())
    assert summary["device_diagnostics"]["let_go"].get("tab closed", 0) >= 1
    assert summary["browser"]["pages"] == 2


GAMEPAD = """
// A gamepad for the page's Gamepad API code: none is plugged into this machine, so the
// page's navigator.getGamepads answers with one whose stick and button the test sets.
window.__pad = { axes: [0, 0, 0, 0], buttons: Array.from({ length: 16 }, () => ({ pressed: false, value: 0 })),
                 connected: true, id: "test pad", index: 0, mapping: "standard" };
navigator.getGamepads = () => [window.__pad];
"""


def test_keys_wheel_gain_and_gamepad_drive_the_master(browser, pair):
    p = pair()
    page, problems = open_page(browser, p.url)
    page.add_init_script(GAMEPAD)
    page.reload()
    page.wait_for_function("document.getElementById('link').textContent === 'up'", timeout=20000)
    t0 = time.monotonic()
    page.keyboard.down("ArrowRight")  # 0.1 m/s of the goal while held
    page.wait_for_timeout(800)
    page.keyboard.up("ArrowRight")
    page.wait_for_timeout(1000)
    t_keys = time.monotonic()
    for _ in range(5):  # the gain down by 0.1 a press
        page.keyboard.press("-")
    page.wait_for_function("document.getElementById('gainv').textContent.includes('set 0.50')", timeout=15000)
    page.mouse.move(640, 360)
    for _ in range(6):  # the wheel: depth
        page.mouse.wheel(0, -100)
    page.wait_for_timeout(1000)
    t_wheel = time.monotonic()
    page.evaluate("window.__pad.axes[1] = -1")  # the stick up: the goal up
    page.wait_for_timeout(600)
    page.evaluate("window.__pad.axes[1] = 0; window.__pad.buttons[0].pressed = true")  # A: the clutch
    page.wait_for_function("document.getElementById('clutch').textContent.startsWith('CLUTCHED')", timeout=15000)
    page.evaluate("window.__pad.buttons[0].pressed = false")
    page.wait_for_function("document.getElementById('clutch').textContent === 'engaged'", timeout=15000)
    page.wait_for_timeout(800)
    t_pad = time.monotonic()
    page.close()
    m, s = p.stop()
    assert not problems, problems
    dist = lambda a, b: max(abs(x - y) for x, y in zip(at(m, "q_m", a), at(m, "q_m", b)))
    assert dist(t0, t_keys) > 0.1, "the arrow key moved the master too little"
    assert dist(t_keys, t_wheel) > 0.02, "the wheel moved the master too little"
    assert dist(t_wheel, t_pad) > 0.05, "the gamepad's stick moved the master too little"
    assert 1 in m["clutch"] and m["clutch"][-1] == 0
    assert m["feedback_gain"][-1] == 0.5 and max(m["feedback_gain"]) == 1.0


def test_the_wall_is_felt_against_the_pull_and_the_readme_figure(browser, pair, tmp_path):
    """paper.yaml's side sponge on both daemons: the person pulls the master past it, the slave
    stops on it, and the master's feedback pulls the stylus back against the hand (the spring
    between the goal and the tip stays stretched).  The screenshot is the README's figure
    (written to docs/figures/browser.png with TELEOP_UPDATE_FIGURES=1)."""
    p = pair("--scenario", "config/scenarios/paper.yaml", slave_args=("--scenario", "config/scenarios/paper.yaml"))
    page, problems = open_page(browser, p.url)
    page.wait_for_timeout(800)
    page.mouse.move(640, 360)
    page.mouse.down()
    page.mouse.move(520, 345, steps=20)  # to the left: joint 1 positive, into the sponge past 8 degrees
    page.wait_for_timeout(1500)
    t_shot = time.monotonic()
    page.screenshot(path=str(tmp_path / "browser.png"))
    if os.environ.get("TELEOP_UPDATE_FIGURES"):
        page.screenshot(path=str(FIGURE))
    pull = page.evaluate("document.getElementById('pull').textContent")
    page.mouse.up()
    page.close()
    m, s = p.stop()
    assert not problems, problems
    k = next(i for i, t in enumerate(s["t"]) if t >= t_shot)
    assert s["contact"][k] == 1 and s["q_s1"][k] < 0.25, "the slave is not on the sponge"
    j = next(i for i, t in enumerate(m["t"]) if t >= t_shot)
    assert m["q_m1"][j] > s["q_s1"][k] + 0.1  # the hand pulled the master past where the slave stopped
    assert m["tau_h1"][j] < -0.1  # and the feedback pulls it back, against the hand
    assert max(abs(float(f)) for f in pull.split()) > 0.5  # N: the hand's spring stays stretched
    assert (tmp_path / "browser.png").stat().st_size > 10000
