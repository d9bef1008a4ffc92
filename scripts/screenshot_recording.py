"""Screenshot a replay's Rerun recording as the Rerun web viewer shows it, without a GPU.

    python scripts/screenshot_recording.py RRD OUT.png [--time S] [--tab NAME]
        [--size 1600x1000] [--wait 45]

Serves RRD with ``rerun --serve-web``, opens the viewer in headless Chromium (software
rasterizer: SwiftShader through ANGLE), waits for the wasm viewer to load, moves the time cursor
to ``--time`` seconds of drive time, shows tab ``--tab`` (one of the recording's tabs: Compare,
Planner stages, More series, Summary) and saves a PNG. Needs Debian's ``chromium`` and
``chromium-driver`` (``apt-get install chromium chromium-driver``) and selenium
(``pip install 'ehmpp[screenshot]'``). A tool for looking, not a test dependency.

The tab is chosen by serving a blueprint file (``.rbl``, the recording's own layout with that tab
active) next to the recording; the time by the ``#when=drive_time@<S>s`` fragment of the data URL.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
from pathlib import Path

CHROME_FLAGS = ("--headless=new", "--no-sandbox", "--use-gl=angle", "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--no-first-run",
                "--disable-dev-shm-usage", "--disable-renderer-backgrounding",
                "--disable-background-timer-throttling", "--disable-backgrounding-occluded-windows")


# Where the time panel's time field sits, from the viewer's bottom-right corner (pixels).
TIME_FIELD_FROM_CORNER = (100, 14)


class ToolError(Exception):
    """A problem the user can fix; printed as one line, exit 2."""


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("rrd", type=Path, help="the recording (replay.rrd)")
    p.add_argument("out", type=Path, help="the PNG to write")
    p.add_argument("--time", type=float, default=None, help="drive time in seconds to show")
    p.add_argument("--tab", default=None, help="tab to show (default: the recording's first)")
    p.add_argument("--size", default="1600x1000", help="viewport WIDTHxHEIGHT in pixels")
    p.add_argument("--wait", type=float, default=45.0,
                   help="seconds to let the viewer load and draw (slower on a busy machine)")
    p.add_argument("--chromium", default=None, help="Chromium binary (default: chromium on PATH)")
    p.add_argument("--chromedriver", default=None, help="chromedriver (default: on PATH)")
    return p.parse_args(argv)


def free_port() -> int:
    """A TCP port nobody listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for_port(port: int, proc: subprocess.Popen, timeout_s: float) -> None:
    """Until ``port`` accepts connections; ToolError if ``proc`` dies or time runs out."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise ToolError(f"rerun --serve-web exited with code {proc.returncode}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.5)
    raise ToolError(f"rerun --serve-web did not listen on port {port} within {timeout_s:.0f} s")


def stop_group(proc: subprocess.Popen) -> None:
    """Stop ``proc`` and its children: the ``rerun`` on PATH is a wrapper that starts the viewer
    binary as a child, which outlives a plain terminate. ``proc`` leads its own session (started
    with ``start_new_session``), so its process group is exactly what this script started."""
    for sig, wait_s in ((signal.SIGTERM, 10.0), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(timeout=wait_s)
            os.killpg(proc.pid, 0)  # the group may outlive its leader
            time.sleep(0.5)
        except (subprocess.TimeoutExpired, ProcessLookupError):
            continue


def rerun_executable() -> str:
    """The `rerun` CLI of the rerun-sdk wheel: next to this Python first, then on PATH."""
    here = Path(sys.executable).parent / "rerun"
    exe = str(here) if here.is_file() else shutil.which("rerun")
    if exe is None:
        raise ToolError("rerun: command not found (pip install rerun-sdk)")
    return exe


def drivers_in(rrd: Path) -> list[str]:
    """The drivers a recording holds (top-level entities with a ``series`` group), in its order."""
    from rerun.chunk import RrdReader

    from replay.sim.recording_style import DRIVER_ORDER

    paths = RrdReader(rrd).store().schema().entity_paths()
    found = {p.split("/")[1] for p in paths if p.count("/") >= 3 and p.split("/")[2] == "series"}
    return [d for d in DRIVER_ORDER if d in found] + sorted(found - set(DRIVER_ORDER))


def write_tab_blueprint(rrd: Path, tab: str, folder: Path) -> Path:
    """The recording's layout with ``tab`` active, as an ``.rbl`` file in ``folder``."""
    from replay.sim.recording_blueprint import TABS, build_blueprint
    from replay.sim.recording_style import APPLICATION_ID

    if tab not in TABS:
        raise ToolError(f"--tab: unknown tab {tab!r}; expected one of {', '.join(TABS)}")
    path = folder / "tab.rbl"
    build_blueprint(drivers_in(rrd), active_tab=tab).save(APPLICATION_ID, path)
    return path


def viewer_url(web_port: int, grpc_port: int, t: float | None) -> str:
    """The web viewer page opening the served recording, at drive time ``t`` if given."""
    data = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
    if t is not None:
        data += f"#when=drive_time@{t:.3f}s"
    return f"http://127.0.0.1:{web_port}/?url={urllib.parse.quote(data, safe='')}"


def make_driver(width: int, height: int, chromium: str | None, chromedriver: str | None):
    """Headless Chromium under selenium with an exact ``width`` x ``height`` viewport."""
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError as err:
        raise ToolError("selenium is not installed (pip install 'ehmpp[screenshot]')") from err
    binary = chromium or shutil.which("chromium") or shutil.which("chromium-browser")
    drv = chromedriver or shutil.which("chromedriver")
    if binary is None or drv is None:
        raise ToolError("chromium / chromedriver not found (apt-get install chromium chromium-driver)")
    opts = webdriver.ChromeOptions()
    opts.binary_location = binary
    for flag in (*CHROME_FLAGS, f"--window-size={width},{height}"):
        opts.add_argument(flag)
    driver = webdriver.Chrome(service=Service(drv), options=opts)
    driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride",
                           {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})
    return driver


def save_screenshot(driver, out: Path, attempts: int = 12, pause_s: float = 15.0) -> None:
    """A PNG of the page, retried: the software renderer can be too busy (a frame of the viewer
    takes seconds on a loaded machine) to answer in time."""
    from selenium.common.exceptions import WebDriverException

    out.parent.mkdir(parents=True, exist_ok=True)
    last = "no answer"
    for _ in range(attempts):
        try:
            tmp = out.with_name(f".{out.name}.tmp.png")
            if driver.save_screenshot(str(tmp)):
                tmp.replace(out)
                return
        except WebDriverException as err:
            last = str(err).splitlines()[0]
        time.sleep(pause_s)
    raise ToolError(f"screenshot failed after {attempts} attempts: {last}")


def set_time(driver, width: int, height: int, t: float) -> None:
    """Type ``t`` seconds into the time panel's time field (bottom right of the viewer).

    The viewer is an egui canvas, so the field is reached by position: the collapsed time panel
    of the recording's layout keeps it ``TIME_FIELD_FROM_CORNER`` from the bottom-right corner.
    """
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys

    canvas = driver.find_element("id", "the_canvas_id")
    dx, dy = TIME_FIELD_FROM_CORNER
    x, y = width - dx - width / 2, height - dy - height / 2  # offsets from the canvas centre
    ActionChains(driver).move_to_element_with_offset(canvas, int(x), int(y)).double_click().perform()
    time.sleep(2.0)
    ActionChains(driver).key_down(Keys.CONTROL).send_keys("a").key_up(Keys.CONTROL) \
        .send_keys(f"{t:g}s").send_keys(Keys.ENTER).perform()


def screenshot(args: argparse.Namespace) -> Path:
    """Serve, open, wait, shoot; everything started here is stopped again."""
    if not args.rrd.is_file():
        raise ToolError(f"{args.rrd}: recording not found")
    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
    except ValueError as err:
        raise ToolError(f"--size: expected WIDTHxHEIGHT, got {args.size!r}") from err
    web_port, grpc_port = free_port(), free_port()
    with tempfile.TemporaryDirectory(prefix="ehmpp-shot-") as tmp:
        extra = [str(write_tab_blueprint(args.rrd, args.tab, Path(tmp)))] if args.tab else []
        log = open(Path(tmp) / "rerun.log", "w")
        server = subprocess.Popen([rerun_executable(), "--serve-web", "--web-viewer-port", str(web_port),
                                   "--port", str(grpc_port), str(args.rrd), *extra],
                                  stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        driver = None
        try:
            wait_for_port(web_port, server, 60.0)
            driver = make_driver(width, height, args.chromium, args.chromedriver)
            driver.set_page_load_timeout(120)
            driver.get(viewer_url(web_port, grpc_port, args.time))
            time.sleep(args.wait)
            if args.time is not None:
                set_time(driver, width, height, args.time)
                time.sleep(args.wait / 3)
            save_screenshot(driver, args.out)
        finally:
            if driver is not None:
                driver.quit()
            stop_group(server)
            log.close()
    return args.out


def _stop(signum: int, _frame: object) -> None:
    raise SystemExit(128 + signum)  # unwinds through `screenshot`'s cleanup


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    signal.signal(signal.SIGTERM, _stop)  # e.g. `timeout`: still stop the server and browser
    try:
        out = screenshot(args)
    except ToolError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except Exception as err:  # noqa: BLE001 - the browser or its driver went away: one line, not a trace
        print(f"error: the browser failed ({type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''})",
              file=sys.stderr)
        return 1
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
