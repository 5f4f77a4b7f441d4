"""The real meter in a real viewer: the Rerun web viewer in headless Chromium (DevTools protocol).

Two end-to-end runs, each a ``vmeter`` subprocess serving gRPC + the web viewer on 127.0.0.1:

* ``vmeter run --live --json`` for 60 s under the paper's flat 0.149 m/s² PSD, rendered by
  Chromium: mid-run every panel but the raw one is filled, and once the viewer has ingested the
  whole stream every panel is (a pixel check per panel region).  When the run has ended the
  command says so and keeps serving it: a viewer opened *after* the end still gets the whole
  run (every panel filled), until Ctrl-C stops the server.  (Software-rendered on two shared
  cores the web viewer ingests the live stream slower than real time, and while it is catching
  up its cursor-relative raw window stays empty.)  No assertion on timing: the machine is shared.
* ``vmeter view REC.mcap --live`` on a shipped recording (or one made by ``vmeter run``): every
  panel filled.

Screenshots go to the test's tmp_path; ``tools/screenshots`` runs these tests with
``VMETER_SCREENSHOT_DIR=docs/img`` to regenerate docs/img/live_view.png and view_recording.png.

Negative controls keep the pixel check honest: a blank page, the viewer while it loads, the viewer
with no recording, and (for the raw panel's shape check) the old screenshot in which s1/s2 were
drawn as vertical lines against a ±1 µm axis (docs/img/view_raw_flaw.png, that panel cropped).
"""

from __future__ import annotations

import asyncio
import base64
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from vmeter.view import layout as L

ROOT = Path(__file__).resolve().parents[1]
IMG = ROOT / "docs" / "img"
LIVE_SHOT = "live_view.png"
RECORDING_SHOT = "view_recording.png"
RAW_FLAW = IMG / "view_raw_flaw.png"  # read only (the negative control)
WIDTH, HEIGHT = 1600, 1000
#: The viewer's top bar and its collapsed time panel, pixels (measured on a 1600×1000 shot).
TOP_PX, BOTTOM_PX = 36, 29
LIVE_DURATION_S = 60.0

pytestmark = pytest.mark.slow


# ------------------------------------------------------------------------------ pixel checks

def _rgb(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(float) / 255.0


def colourful(im: np.ndarray) -> np.ndarray:
    """Saturated pixels: plotted lines and points (the viewer's chrome is grey/white)."""
    mx, mn = im.max(axis=2), im.min(axis=2)
    return ((mx - mn) / np.maximum(mx, 1e-6) > 0.3) & (mx > 0.3)


def _split(lo: float, hi: float, shares) -> list[tuple[float, float]]:
    edges = lo + (hi - lo) * np.concatenate([[0.0], np.cumsum(shares)]) / np.sum(shares)
    return list(zip(edges[:-1], edges[1:]))


def panel_boxes(width: int = WIDTH, height: int = HEIGHT) -> dict[str, tuple[int, int, int, int]]:
    """Pixel box (x0, y0, x1, y1) of each panel's plot area, from the blueprint's shares."""
    cols = _split(0, width, L.COLUMN_SHARES)
    top, bottom = TOP_PX, height - BOTTOM_PX
    boxes = {}

    def put(name, x, y):
        # leave out the panel's title bar (≈ 26 px) and a margin on the other sides
        boxes[name] = (int(x[0]) + 8, int(y[0]) + 30, int(x[1]) - 8, int(y[1]) - 8)

    r = _split(top, bottom, L.SIGNAL_ROW_SHARES)
    put("raw", cols[0], r[0])
    put("demod", cols[0], r[1])
    for name, x in zip(("drive_freq", "drive_gain", "lock", "density"),
                       _split(*cols[0], L.DRIVE_ROW_SHARES)):
        put(name, x, r[2])
    r = _split(top, bottom, L.READING_ROW_SHARES)
    for name, y in zip(("dphi", "flow", "casing"), r[:3]):
        put(name, cols[1], y)
    r = _split(top, bottom, L.MODEL_ROW_SHARES)
    put("tube", cols[2], r[0])
    put("transmissibility", cols[2], r[1])
    for name, x in zip(("psd", "cum_rms"), _split(*cols[2], (1, 1))):
        put(name, x, r[2])
    return boxes


#: Colourful pixels a filled panel shows at least (a thin flat line across one of the narrow
#: drive panels ≈ 300; a legend chip alone ≈ 45).
MIN_PIXELS = 150


def panel_counts(png: bytes) -> dict[str, int]:
    c = colourful(_rgb(png))
    return {k: int(c[y0:y1, x0:x1].sum()) for k, (x0, y0, x1, y1) in panel_boxes().items()}


def column_coverage(panel: np.ndarray) -> float:
    """Fraction of pixel columns holding a plotted (colourful) pixel: a sine drawn to scale
    covers nearly all; the same sine clipped by a far too small y range is a few vertical
    lines (≈ 10 %)."""
    c = colourful(panel)
    return float(c.any(axis=0).mean())


def raw_panel(png: bytes) -> np.ndarray:
    x0, y0, x1, y1 = panel_boxes()["raw"]
    # the legend sits bottom left: keep its rows out of the coverage
    return _rgb(png)[y0:y1 - 60, x0 + 30:x1]


def empty_panels(png: bytes) -> list[str]:
    return [k for k, n in panel_counts(png).items() if n < MIN_PIXELS]


def all_panels_filled(png: bytes) -> bool:
    return not empty_panels(png) and column_coverage(raw_panel(png)) > 0.6


def test_pixel_check_rejects_the_vertical_line_flaw():
    """The negative control of the raw panel's shape check: the old ±1 µm screenshot."""
    from PIL import Image

    flawed = np.asarray(Image.open(RAW_FLAW).convert("RGB")).astype(float) / 255.0
    assert colourful(flawed).sum() > 2000          # plenty of coloured pixels ...
    assert column_coverage(flawed[:-60, 30:]) < 0.3  # ... but only as vertical lines


# ------------------------------------------------------------------------------ the browser

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Chromium:
    """Headless Chromium driven over the DevTools protocol (tornado websocket client)."""

    def __init__(self):
        exe = shutil.which("chromium") or shutil.which("chromium-browser")
        if exe is None:
            pytest.skip("chromium is not installed and tools/install-system-deps could not "
                        "install it (not root / no apt)")
        self.port = _free_port()
        self.profile = tempfile.mkdtemp(prefix="vmeter-chromium-")
        cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
               "--no-first-run", "--disable-background-networking", "--disable-component-update",
               "--disable-sync", f"--user-data-dir={self.profile}",
               f"--remote-debugging-port={self.port}", "--remote-allow-origins=*",
               f"--window-size={WIDTH},{HEIGHT}", "about:blank"]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                     start_new_session=True)
        t_end = time.monotonic() + 30
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{self.port}/json/list", timeout=1) as r:
                    pages = [p for p in json.load(r) if p.get("type") == "page"]
                if pages:
                    self.ws_url = pages[0]["webSocketDebuggerUrl"]
                    break
            except OSError:
                pass
            if self.proc.poll() is not None or time.monotonic() > t_end:
                self.close()
                raise RuntimeError("headless chromium did not start")
            time.sleep(0.2)

    def close(self):
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)      # its own session: renderers too
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
        shutil.rmtree(self.profile, ignore_errors=True)

    def run(self, script):
        """Run ``script(page)`` with a :class:`_Page` on the browser's tab."""
        import tornado.websocket

        async def main():
            ws = await tornado.websocket.websocket_connect(self.ws_url, max_message_size=256 << 20)
            try:
                page = _Page(ws)
                await page.call("Page.enable")
                await page.call("Emulation.setDeviceMetricsOverride", width=WIDTH, height=HEIGHT,
                                deviceScaleFactor=1, mobile=False)
                return await script(page)
            finally:
                ws.close()

        return asyncio.run(main())


class _Page:
    def __init__(self, ws):
        self.ws = ws
        self._id = 0

    async def call(self, method, **params):
        """One CDP command; events in between are ignored."""
        self._id += 1
        my = self._id
        await self.ws.write_message(json.dumps({"id": my, "method": method, "params": params}))
        while True:
            msg = json.loads(await self.ws.read_message())
            if msg.get("id") == my:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg["result"]

    async def shot(self) -> bytes:
        return base64.b64decode((await self.call("Page.captureScreenshot", format="png"))["data"])

    async def wait_filled(self, timeout_s: float, still_ok=lambda: True) -> bytes:
        """Screenshots every 2.5 s until every panel is filled (returns the last one)."""
        t_end = time.monotonic() + timeout_s
        png = await self.shot()
        while not all_panels_filled(png) and time.monotonic() < t_end and still_ok():
            await asyncio.sleep(2.5)
            png = await self.shot()
        return png

    async def blank(self) -> bytes:
        await self.call("Page.navigate", url="about:blank")
        await asyncio.sleep(0.5)
        return await self.shot()


# ------------------------------------------------------------------------------ vmeter children

class Vmeter:
    """A ``vmeter`` subprocess whose stderr is read line by line (for the viewer URL)."""

    def __init__(self, *args, cwd=None):
        env = dict(os.environ, RERUN_ANALYTICS="off", PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen([sys.executable, "-m", "vmeter.cli", *map(str, args)],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     env=env, cwd=cwd)
        self.err: list[str] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self):
        for line in self.proc.stderr:
            self.err.append(line.rstrip("\n"))

    def wait_line(self, needle: str, timeout_s: float = 120.0) -> str:
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            for line in list(self.err):
                if needle in line:
                    return line
            if self.proc.poll() is not None:
                break
            time.sleep(0.1)
        raise AssertionError(f"no {needle!r} from vmeter; stderr: {self.err[-5:]}")

    def url(self) -> str:
        return self.wait_line("live view at").split("live view at", 1)[1].strip()

    def finish(self, timeout_s: float) -> tuple[int, str]:
        out = self.proc.communicate(timeout=timeout_s)[0]
        self._t.join(5)
        return self.proc.returncode, out

    def stop(self):
        """Ctrl-C (the run closes its viewer server), then harder if need be."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(90)  # (a loaded host: the viewer server closes slowly)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def _listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.5):
            return True
    except OSError:
        return False


@pytest.fixture(scope="module")
def shaker_psd(tmp_path_factory):
    """The paper's flat 10–500 Hz, 0.149 m/s² RMS case as a PSD file."""
    from vmeter.frequency.transfer import flat_psd
    from vmeter.psdfile import write_psd_csv

    path = tmp_path_factory.mktemp("psd") / "flat_0149.csv"
    write_psd_csv(path, *flat_psd(0.149, 10.0, 500.0, 50))
    return path


# ------------------------------------------------------------------------------ live run

@pytest.fixture(scope="module")
def live_run(shaker_psd):
    """A 60 s ``vmeter run --live`` (the real meter) watched by Chromium when there is one."""
    run = Vmeter("run", "--live", "--json", "--no-record", "--duration", LIVE_DURATION_S,
                 "--psd", shaker_psd, "--seed", 1)
    shots: dict[str, bytes] = {}
    browser = None
    served_after_end = None
    try:
        url = run.url()
        t_end = time.monotonic() + LIVE_DURATION_S            # about when the run ends
        port = int(url.split("//", 1)[1].split("/", 1)[0].split(":")[1])
        if shutil.which("chromium") or shutil.which("chromium-browser"):
            browser = Chromium()

            async def script(page):
                await page.call("Page.navigate", url=url)
                await asyncio.sleep(1.0)
                shots["loading"] = await page.shot()
                await asyncio.sleep(4.0)
                # mid-run: the viewer renders while the meter runs
                while time.monotonic() < t_end - LIVE_DURATION_S / 2 and run.proc.poll() is None:
                    await asyncio.sleep(0.5)
                shots["during"] = await page.shot()
                # A software-rendered viewer on a loaded machine ingests slower than real time:
                # the raw panel fills once it has caught up.
                while not any("serving the finished run" in ln for ln in run.err) \
                        and run.proc.poll() is None:
                    await asyncio.sleep(0.5)
                shots["after"] = await page.wait_filled(240.0)  # (a deadline)
                # the run has ended: a viewer opened now still gets all of it from the server
                await page.blank()
                await page.call("Page.navigate", url=url)
                await asyncio.sleep(3.0)
                shots["reopened"] = await page.wait_filled(240.0)
                shots["blank"] = await page.blank()

            browser.run(script)
        else:
            run.wait_line("serving the finished run", timeout_s=LIVE_DURATION_S + 120.0)
        served_after_end = run.proc.poll() is None and _listening(port)
        run.stop()                                            # Ctrl-C
        rc, out = run.finish(timeout_s=60.0)
    finally:
        if browser is not None:
            browser.close()
        run.stop()
    assert rc == 0, run.err[-5:]
    return {"summary": json.loads(out), "shots": shots, "stderr": run.err, "web_port": port,
            "served_after_end": served_after_end}


def test_live_run_serves_the_finished_run_until_ctrl_c(live_run):
    s = live_run["summary"]
    assert s["duration_s"] == LIVE_DURATION_S
    # informational only (a shared machine): how the paced run kept up
    print(f"\nlive 60 s run: lag at the last chunk {1e3 * s['realtime_lag_s']:.1f} ms, "
          f"CPU {s['cpu_s']:.1f} s")
    assert not any("warning" in line for line in live_run["stderr"]), live_run["stderr"]
    said = [ln for ln in live_run["stderr"] if "serving the finished run" in ln]
    assert len(said) == 1 and "Ctrl-C" in said[0]
    # after the run ended the process and its viewer server were still there ...
    assert live_run["served_after_end"]
    # ... and Ctrl-C stopped the server on the way out
    assert not _listening(live_run["web_port"])


def test_live_run_renders_every_panel_in_chromium(live_run, tmp_path):
    shots = live_run["shots"]
    if not shots:
        pytest.skip("chromium is not installed")
    for name, png in shots.items():
        (tmp_path / f"{name}.png").write_bytes(png)
    for name in ("loading", "blank"):
        assert not all_panels_filled(shots[name]), f"the check passes the {name} page"
        assert len(empty_panels(shots[name])) >= 8, (name, panel_counts(shots[name]))
    # mid-run the panels fill as the run goes (a software-rendered viewer on two loaded cores
    # may lag: the raw window and at most one more panel may still be empty); after the run
    # every panel must be filled, also in a viewer opened after the run had ended
    assert len(set(empty_panels(shots["during"])) - {"raw"}) <= 1, panel_counts(shots["during"])
    _check_and_keep(shots["reopened"], "live_after_end.png", tmp_path)
    _check_and_keep(shots["after"], LIVE_SHOT, tmp_path)


def _check_and_keep(after: bytes, name: str, tmp_path: Path) -> None:
    """Every panel filled and s1/s2 drawn to scale; only then is the shot kept where
    ``VMETER_SCREENSHOT_DIR`` says (tools/screenshots: docs/img)."""
    (tmp_path / name).write_bytes(after)                 # to look at when it fails
    assert not empty_panels(after), (panel_counts(after), tmp_path / name)
    assert column_coverage(raw_panel(after)) > 0.6, ("s1/s2 not drawn to scale", tmp_path / name)
    keep = os.environ.get("VMETER_SCREENSHOT_DIR")
    if keep:
        Path(keep, name).write_bytes(after)


# ------------------------------------------------------------------------------ recordings

def _shipped_recording() -> Path | None:
    out = subprocess.run(["git", "ls-files", "recordings/*.mcap"], cwd=ROOT, text=True,
                         capture_output=True).stdout.split()
    files = sorted((ROOT / f for f in out if (ROOT / f).is_file()), key=lambda p: p.stat().st_size)
    return files[0] if files else None


@pytest.fixture(scope="module")
def recording(tmp_path_factory, shaker_psd):
    shipped = _shipped_recording()
    if shipped is not None:
        return shipped
    path = tmp_path_factory.mktemp("rec") / "shaken.mcap"
    r = subprocess.run([sys.executable, "-m", "vmeter.cli", "run", "--duration", "6", "--psd",
                        str(shaker_psd), "--record", str(path), "--seed", "2"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return path


def test_view_recording_fills_every_panel_in_chromium(recording, tmp_path):
    view = Vmeter("view", recording, "--live", "--serve-s", 400)
    browser = None
    try:
        url = view.url()
        view.wait_line("serving", timeout_s=120)
        browser = Chromium()
        base = url.split("?", 1)[0]

        async def script(page):
            shots = {}
            await page.call("Page.navigate", url=base)      # the viewer with no recording
            await asyncio.sleep(15.0)
            shots["empty"] = await page.shot()
            await page.call("Page.navigate", url=url)
            await asyncio.sleep(3.0)
            # (a deadline, not a timing check: Rerun 0.47's software-rendered viewer took ~80 s
            # to ingest the 23 s shipped recording on the loaded 2-core machine)
            shots["after"] = await page.wait_filled(240.0)
            shots["blank"] = await page.blank()
            return shots

        shots = browser.run(script)
    finally:
        if browser is not None:
            browser.close()
        view.stop()
    for name, png in shots.items():
        (tmp_path / f"{name}.png").write_bytes(png)
    for name in ("empty", "blank"):
        assert not all_panels_filled(shots[name]), f"the check passes the {name} page"
        assert len(empty_panels(shots[name])) >= 8, (name, panel_counts(shots[name]))
    _check_and_keep(shots["after"], RECORDING_SHOT, tmp_path)


# ------------------------------------------------------------------------------ a floor log

FLOOR_SHOT = "view_floor_log.png"


def floor_boxes(width: int = WIDTH, height: int = HEIGHT) -> dict[str, tuple[int, int, int, int]]:
    """Pixel box of each plotted panel of the floor layout (layout.floor_blueprint)."""
    cols = _split(0, width, L.FLOOR_COLUMN_SHARES)
    top, bottom = TOP_PX, height - BOTTOM_PX
    left = _split(top, bottom, L.FLOOR_LEFT_ROW_SHARES)
    right = _split(top, bottom, L.FLOOR_RIGHT_ROW_SHARES)

    def box(x, y):
        return (int(x[0]) + 8, int(y[0]) + 30, int(x[1]) - 8, int(y[1]) - 8)

    return {"acceleration": box(cols[0], left[0]), "psd": box(cols[1], right[0]),
            "cumulative": box(cols[1], right[1])}


def floor_counts(png: bytes) -> dict[str, int]:
    c = colourful(_rgb(png))
    return {k: int(c[y0:y1, x0:x1].sum()) for k, (x0, y0, x1, y1) in floor_boxes().items()}


@pytest.fixture(scope="module")
def floor_log(tmp_path_factory):
    """A floor log as an accelerometer logger writes it: a CSV of ax, ay, az (1 g on z) at
    1 kHz for 30 s, imported by ``vmeter import``."""
    from test_view_floor import write_floor_csv

    d = tmp_path_factory.mktemp("floor")
    src = write_floor_csv(d / "floor.csv", fs_hz=1000.0, duration_s=30.0)
    out = d / "floor.mcap"
    r = subprocess.run([sys.executable, "-m", "vmeter.cli", "import", str(src), "--record",
                        str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return out


def test_view_floor_log_in_chromium(floor_log, tmp_path):
    """``vmeter view`` of a floor log in the web viewer: the floor layout, its acceleration,
    PSD and cumulative σ_Δφ panels drawn (and, as negative controls, not on a blank page or
    in the viewer without the recording)."""
    view = Vmeter("view", floor_log, "--live", "--serve-s", 240)
    browser = None
    try:
        url = view.url()
        view.wait_line("serving", timeout_s=120)
        browser = Chromium()
        base = url.split("?", 1)[0]

        async def script(page):
            shots = {}
            await page.call("Page.navigate", url=base)
            await asyncio.sleep(15.0)
            shots["empty"] = await page.shot()
            await page.call("Page.navigate", url=url)
            await asyncio.sleep(3.0)
            t_end = time.monotonic() + 120.0
            png = await page.shot()
            while min(floor_counts(png).values()) < MIN_PIXELS and time.monotonic() < t_end:
                await asyncio.sleep(2.5)
                png = await page.shot()
            shots["after"] = png
            shots["blank"] = await page.blank()
            return shots

        shots = browser.run(script)
    finally:
        if browser is not None:
            browser.close()
        view.stop()
    for name, png in shots.items():
        (tmp_path / f"floor_{name}.png").write_bytes(png)
    for name in ("empty", "blank"):
        assert min(floor_counts(shots[name]).values()) < MIN_PIXELS, (name,
                                                                      floor_counts(shots[name]))
    after = shots["after"]
    assert min(floor_counts(after).values()) >= MIN_PIXELS, (floor_counts(after),
                                                             tmp_path / "floor_after.png")
    keep = os.environ.get("VMETER_SCREENSHOT_DIR")
    if keep:
        Path(keep, FLOOR_SHOT).write_bytes(after)
