"""Driving the dashboard page in headless Chromium (Debian's ``chromium`` + PyPI ``playwright``).

Playwright never downloads a browser here: it launches the system Chromium by explicit path.
Used by the dashboard tests, the soak (a real client connected for the whole run) and
``python -m dashboards.browser --out docs/dashboard.png`` (the README screenshot).
"""
from __future__ import annotations

import argparse
import os
import shutil
import time
from contextlib import contextmanager
from typing import Iterator

import cv2
import numpy as np

from streampi.types import CAMERAS

CHROMIUM_ARGS = (
    "--no-sandbox",  # we run as root in a container
    "--disable-gpu",
    "--enable-unsafe-swiftshader",  # WebGL (the 3D scene) on the CPU
    "--use-angle=swiftshader",
    "--disable-background-networking",  # no calls home on a closed network
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
)

# s; how long a page call (a click, a screenshot) may take. Beside the sim, the policy and the executor on a 2-core
# CPU, the software-WebGL page answers a click in 5-7 s (session 31), two to three times slower when the host is
# loaded: a 20 s click timeout failed there now and then.
PAGE_TIMEOUT = 60.0


def chromium_path() -> str:
    for p in (os.environ.get("STREAMPI_CHROMIUM"), shutil.which("chromium"), "/usr/bin/chromium",
              "/usr/lib/chromium/chromium"):
        if p and os.path.exists(p):
            return p
    raise FileNotFoundError("no Chromium found: apt-get install chromium (make sysdeps does), "
                            "or set STREAMPI_CHROMIUM")


@contextmanager
def open_page_socket(port: int, host: str = "127.0.0.1") -> Iterator:
    """A viser client without a browser: the page's websocket, its messages read and dropped on a thread.
    Enough for the server to count a page as open (tests of what the dashboard does with and without one):
    viser counts a client from its first camera pose, which a page sends once its 3D view is up."""
    import threading

    import msgpack
    import viser
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    ws = connect(f"ws://{host}:{port}", subprotocols=[f"viser-v{viser.__version__}"], max_size=None)
    ws.send(msgpack.packb({"type": "ViewerCameraMessage", "wxyz": [1.0, 0.0, 0.0, 0.0], "position": [1.0, 1.0, 1.0],
                           "fov": 1.0, "near": 0.01, "far": 100.0, "image_height": 480, "image_width": 640,
                           "look_at": [0.0, 0.0, 0.0], "up_direction": [0.0, 0.0, 1.0]}))

    def drain() -> None:
        try:
            while True:
                ws.recv()
        except (ConnectionClosed, OSError):
            pass

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    try:
        yield ws
    finally:
        ws.close()
        reader.join(timeout=5)


@contextmanager
def open_page(url: str, width: int = 1600, height: int = 1000, timeout: float = PAGE_TIMEOUT,
              scale: float = 1.0) -> Iterator:
    """A Playwright page on the dashboard, once the page has its first server state.

    ``scale`` < 1 renders the page at fewer device pixels per CSS pixel (same layout): the software-WebGL scene then
    costs about scale² as much to raster per frame, CPU that a running stack on two cores needs."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium_path(), args=list(CHROMIUM_ARGS), headless=True,
                                    timeout=timeout * 1e3)
        try:
            page = browser.new_page(viewport={"width": width, "height": height}, device_scale_factor=scale)
            page.set_default_timeout(timeout * 1e3)
            page.goto(url, timeout=timeout * 1e3)
            # polled on a timer, not on animation frames: a page busy drawing its scene may go seconds between frames
            page.wait_for_function("() => document.getElementById('streampi-estop') !== null", polling=500,
                                   timeout=timeout * 1e3)
            yield page
        finally:
            browser.close()


def wait_for(cond, timeout: float, period: float = 0.2, what: str = "condition"):
    """Poll ``cond()`` until it returns something truthy; raise ``TimeoutError`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    last = None
    while time.monotonic() < deadline:
        last = cond()
        if last:
            return last
        time.sleep(period)
    raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what} (last: {last!r})")


def camera_images(page) -> dict[str, np.ndarray]:
    """(H, W, 3) RGB pixels of each camera as the page shows it, cut from one page screenshot.

    One JS round trip finds the elements (each label's sibling holds the <img>); one screenshot
    covers all three (locator screenshots wait for an element to be "stable", which a 30 Hz image
    never is, and each screenshot costs a full software-WebGL frame)."""
    boxes = page.evaluate(
        """(cams) => {
            const out = {};
            for (const cam of cams) {
                const label = [...document.querySelectorAll("p")].find(e => e.textContent === cam);  // live only
                const img = label && label.nextElementSibling && label.nextElementSibling.querySelector("img");
                if (!img) continue;
                const r = img.getBoundingClientRect();
                out[cam] = [r.x, r.y, r.width, r.height];
            }
            return out;
        }""",
        list(CAMERAS),
    )
    png = page.screenshot(timeout=PAGE_TIMEOUT * 1e3)
    shot = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
    k = shot.shape[1] / page.viewport_size["width"]  # device pixels per CSS pixel (open_page's scale)
    out = {}
    for cam, box in boxes.items():
        x, y, w, h = (v * k for v in box)
        x0, y0 = max(0, int(round(x))), max(0, int(round(y)))
        crop = shot[y0 : int(round(y + h)), x0 : int(round(x + w))]
        if crop.shape[0] >= 2 and crop.shape[1] >= 2:  # on screen
            out[cam] = np.ascontiguousarray(crop)
    return out


def cache_seqs(page) -> list[int]:
    """Sequence numbers of the cache thumbnails on the page, in page order."""
    return [int(s) for s in page.eval_on_selector_all(".streampi-cache-thumb", "els => els.map(e => e.dataset.seq)")]


def cache_images_shown(page) -> int:
    """How many cache thumbnails carry a real image (not the 'frame not seen' placeholder)."""
    return int(page.eval_on_selector_all(".streampi-cache-thumb img", "els => els.length"))


def plot_line_pixels(page) -> list[int]:
    """Per uPlot plot on the page, in page order: how many of its canvas pixels have the series' blue (#2a5ae6),
    i.e. whether it draws a line (its legend swatch is HTML, not in the canvas)."""
    return page.evaluate(
        """() => [...document.querySelectorAll(".uplot canvas")].map(c => {
            if (!c.width || !c.height) return 0;  // a plot that never laid out (what the empty-data bug looks like)
            const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
            let n = 0;
            for (let i = 0; i < d.length; i += 4)
                if (d[i + 3] > 0 && Math.abs(d[i] - 42) < 40 && Math.abs(d[i + 1] - 90) < 40 && d[i + 2] > 180) n++;
            return n;
        })"""
    )


def estop_state(page) -> str:
    """``latched`` | ``holding`` | ``armed`` | ``unknown``, as the banner shows it."""
    return page.get_attribute("#streampi-estop", "data-estop") or ""


def node_row(page, node: str) -> tuple[bool, int] | None:
    """(alive, restarts) of ``node`` in the health table, None if not listed."""
    row = page.locator(f'#streampi-nodes tr[data-node="{node}"]')
    if row.count() == 0:
        return None
    alive = row.get_attribute("data-alive") == "1"
    restarts = int(row.locator("td").nth(2).inner_text().strip() or 0)
    return alive, restarts


def press(page, label: str, timeout: float = PAGE_TIMEOUT) -> None:
    page.get_by_role("button", name=label, exact=True).click(timeout=timeout * 1e3)


def hide_notifications(page) -> None:
    """Hide toasts such as 'Software WebGL rendering detected' (headless Chromium has no GPU)."""
    page.add_style_tag(content=".mantine-Notifications-root { display: none !important; }")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m dashboards.browser", description="screenshot the running dashboard")
    p.add_argument("--url", default="http://127.0.0.1:8080")
    p.add_argument("--out", default="docs/dashboard.png")
    p.add_argument("--wait", type=float, default=8.0, help="seconds to let the page fill before the shot")
    p.add_argument("--size", default="1600x1000")
    args = p.parse_args(argv)
    w, h = (int(v) for v in args.size.split("x"))
    with open_page(args.url, w, h) as page:
        time.sleep(args.wait)
        hide_notifications(page)
        time.sleep(0.5)
        page.screenshot(path=args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
