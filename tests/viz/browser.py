"""Drive Rerun's web viewer in headless Chromium (Debian's ``chromium``, never a downloaded one).

``open_in_browser(rrd, screenshot)`` serves the file on 127.0.0.1 with ``tacticli.viz.serve_web``,
loads the viewer, blocks every request that leaves the machine, waits until the viewer holds the
recording, saves a screenshot and returns what the page showed: the recording the viewer itself
saved back (``WebHandle.save_recording``, read with rerun's reader), console messages and the
screenshot's pixels.
"""

from __future__ import annotations

import base64
import os
import shutil
import socket
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlparse

import numpy as np

CHROMIUM = os.environ.get("TACTICLI_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",  # WebGL through SwiftShader: no GPU on CI machines
]

# Keep a handle on the viewer: wrap WebHandle.start as soon as re_viewer.js defines it.
_HOOK = """
(() => {
  const hook = () => {
    if (typeof wasm_bindgen === "undefined" || !wasm_bindgen.WebHandle) return false;
    const proto = wasm_bindgen.WebHandle.prototype;
    if (proto.__tacticli) return true;
    const start = proto.start;
    proto.start = function (canvas) {
      window.__tacticli_handle = this;
      return start.call(this, canvas);
    };
    proto.__tacticli = true;
    return true;
  };
  const timer = setInterval(() => { if (hook()) clearInterval(timer); }, 1);
})();
"""

# The active recording as RRD bytes (base64), or null while the viewer has none yet.
_SAVE = """
() => {
  const h = window.__tacticli_handle;
  if (!h) return null;
  if (h.has_panicked()) return "PANIC:" + h.panic_message();
  let bytes;
  try { bytes = h.save_recording(); } catch (e) { return null; }
  if (!bytes || bytes.length === 0) return null;
  let s = "";
  for (let i = 0; i < bytes.length; i += 0x8000) {
    s += String.fromCharCode.apply(null, bytes.subarray(i, i + 0x8000));
  }
  return btoa(s);
}
"""


def chromium_available() -> bool:
    return Path(CHROMIUM).is_file() or shutil.which(CHROMIUM) is not None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class BrowserResult:
    screenshot: Path
    saved_rrd: Path | None
    pixels: np.ndarray
    console: list[str] = field(default_factory=list)
    blocked: list[str] = field(default_factory=list)
    panic: str | None = None
    seconds: float = 0.0


def open_in_browser(
    rrd: Path | None,
    screenshot: Path,
    *,
    expect_paths: Collection[str] = (),
    timeout_s: float = 240.0,
    settle_s: float = 3.0,
    viewport: tuple[int, int] = (1280, 800),
    during: Callable[[str], object] | None = None,
) -> BrowserResult:
    """Open ``rrd`` in the web viewer; wait until the viewer's own copy of the recording holds
    every entity of ``expect_paths`` (or any entity), then screenshot. SwiftShader is slow: a
    frame can take seconds on a busy machine, hence the generous timeout.

    ``rrd`` None and ``during``: the viewer opens empty, then ``during(grpc_url)`` streams a
    recording to it as it is made (``--connect grpc_url``): the viewer follows it live."""
    from playwright.sync_api import sync_playwright

    from tacticli.viz import serve_web
    from tacticli.viz.readback import read_rrd

    t0 = time.monotonic()
    grpc_port = free_port()
    proc, url = serve_web(rrd, web_port=free_port(), grpc_port=grpc_port)
    console: list[str] = []
    blocked: list[str] = []
    saved: Path | None = None
    panic: str | None = None
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            try:
                page = browser.new_page(viewport={"width": viewport[0], "height": viewport[1]})

                def route(r):  # loopback only: no fonts, telemetry or example manifests
                    host = urlparse(r.request.url).hostname
                    if host in ("127.0.0.1", "localhost"):
                        return r.continue_()
                    blocked.append(r.request.url)
                    return r.abort()

                page.route("**/*", route)
                page.on(
                    "console",
                    lambda m: (
                        console.append(f"{m.type}: {m.text[:400]}") if m.type != "debug" else None
                    ),
                )
                page.on("pageerror", lambda e: console.append(f"pageerror: {e}"))
                page.add_init_script(_HOOK)
                page.goto(url)
                if during is not None:
                    page.wait_for_timeout(3000)  # the viewer is up before the data come
                    during(f"rerun+http://127.0.0.1:{grpc_port}/proxy")
                deadline = time.monotonic() + timeout_s
                copy = screenshot.with_suffix(".saved.rrd")
                while time.monotonic() < deadline:
                    data = page.evaluate(_SAVE)
                    if isinstance(data, str) and data.startswith("PANIC:"):
                        panic = data[6:]
                        break
                    if data:
                        copy.write_bytes(base64.b64decode(data))
                        try:
                            paths = set(read_rrd(copy).entities)
                        except ValueError:  # only the blueprint so far
                            paths = set()
                        if paths - {"/__properties"} and set(expect_paths) <= paths:
                            saved = copy
                            break
                    page.wait_for_timeout(1000)
                page.wait_for_timeout(settle_s * 1000)  # let the views draw the loaded data
                screenshot.parent.mkdir(parents=True, exist_ok=True)
                left = max(deadline - time.monotonic(), 60.0)
                page.screenshot(path=str(screenshot), timeout=left * 1000)
            finally:
                browser.close()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    from PIL import Image

    pixels = np.asarray(Image.open(screenshot).convert("RGB"))
    return BrowserResult(screenshot, saved, pixels, console, blocked, panic, time.monotonic() - t0)
