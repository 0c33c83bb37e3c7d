"""Open a viewer page in headless Chromium (Playwright driving the system's chromium), wait for
the scene, save a screenshot. External requests are refused and reported: the page must work
offline."""

from __future__ import annotations

import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

from fpte.errors import ViewerError

_LOCAL = ("http://127.0.0.1", "ws://127.0.0.1", "http://localhost", "ws://localhost", "data:", "blob:")


@dataclass(frozen=True)
class Screenshot:
    path: Path
    seconds_to_frame: float  # from opening the page to a rendered frame after ``wait_text`` showed
    external_requests: tuple[str, ...]  # refused requests to anything but this machine
    text: str  # the page's visible text (the GUI panel) when the screenshot was taken


def find_chromium() -> str | None:
    """The chromium executable: $FPTE_CHROMIUM, else chromium / chromium-browser on PATH."""
    env = os.environ.get("FPTE_CHROMIUM")
    if env:
        return env
    for name in ("chromium", "chromium-browser", "google-chrome"):
        p = shutil.which(name)
        if p:
            return p
    return None


def screenshot(
    url: str,
    out: str | Path,
    wait_text: str,
    timeout_s: float = 120.0,
    size: tuple[int, int] = (1280, 800),
    settle_s: float = 1.0,
) -> Screenshot:
    """Load ``url``, wait until ``wait_text`` is on the page and a frame has been drawn, save a PNG."""
    try:
        from playwright.sync_api import Error as PlaywrightError
        from playwright.sync_api import sync_playwright
    except ImportError as exc:
        raise ViewerError("screenshots need playwright: pip install 'fpte[viewer]' playwright") from exc
    exe = find_chromium()
    if exe is None:
        raise ViewerError("no chromium found: apt-get install -y chromium, or set FPTE_CHROMIUM")
    external: list[str] = []

    def route(r: object) -> None:
        req_url = r.request.url  # type: ignore[attr-defined]
        if req_url.startswith(_LOCAL):
            r.continue_()  # type: ignore[attr-defined]
        else:
            external.append(req_url)
            r.abort()  # type: ignore[attr-defined]

    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=exe, args=["--no-sandbox", "--disable-gpu-sandbox"])
            try:
                page = browser.new_page(viewport={"width": size[0], "height": size[1]})
                page.route("**/*", route)
                t0 = time.perf_counter()
                page.goto(url, timeout=timeout_s * 1000)
                page.get_by_text(wait_text).first.wait_for(timeout=timeout_s * 1000)
                page.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
                dt = time.perf_counter() - t0
                # close the "software WebGL" notice, let shading and shadows settle
                page.add_style_tag(
                    content='[class*="mantine-Notification"] { visibility: hidden !important; }'
                )
                page.wait_for_timeout(settle_s * 1000)
                page.screenshot(path=str(out), timeout=timeout_s * 1000)
                text = page.inner_text("body")
            finally:
                browser.close()
    except PlaywrightError as exc:
        raise ViewerError(f"headless chromium could not show {url}: {exc}") from exc
    return Screenshot(out, dt, tuple(external), text)
