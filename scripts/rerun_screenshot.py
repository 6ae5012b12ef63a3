"""Screenshot of the Rerun web viewer showing an .rrd, in headless Chromium (docs/img/rerun_view.png).

    .venv/bin/python scripts/rerun_screenshot.py RRD PNG [SECONDS]

Serves RRD with `rerun --serve-web`, opens the viewer in Chromium (software WebGL) and captures the page
after SECONDS (default 75: the viewer streams the recording in, its time cursor following the newest data).
Chromium's own --screenshot returns before the viewer has loaded, hence the DevTools protocol here."""

import asyncio
import base64
import json
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from pathlib import Path

import websockets


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def capture(ws_url: str, url: str, out: str, wait: float) -> None:
    async with websockets.connect(ws_url, max_size=2**28) as ws:
        calls = 0

        async def call(method, **params):
            nonlocal calls
            calls += 1
            await ws.send(json.dumps({"id": calls, "method": method, "params": params}))
            while (reply := json.loads(await ws.recv())).get("id") != calls:
                pass
            return reply.get("result")

        await call("Emulation.setDeviceMetricsOverride", width=1600, height=900, deviceScaleFactor=1, mobile=False)
        await call("Page.navigate", url=url)
        await asyncio.sleep(wait)
        Path(out).write_bytes(base64.b64decode((await call("Page.captureScreenshot", format="png"))["data"]))


def main(rrd: str, out: str, wait: float = 75.0) -> None:
    grpc, web, devtools = free_port(), free_port(), free_port()
    import rerun_cli

    rerun = Path(rerun_cli.__file__).parent / "rerun"  # the binary: bin/rerun's wrapper outlives a terminate()
    server = subprocess.Popen([rerun, "--serve-web", rrd, "--port", str(grpc), "--web-viewer-port", str(web)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    chrome = subprocess.Popen(["chromium", "--headless", "--no-sandbox", "--use-angle=swiftshader",
                               "--enable-unsafe-swiftshader", "--window-size=1600,900",
                               f"--remote-debugging-port={devtools}", f"--user-data-dir={tempfile.mkdtemp()}",
                               "about:blank"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        for _ in range(100):  # the fresh profile: no blueprint the viewer kept from an earlier run
            try:
                tabs = json.load(urllib.request.urlopen(f"http://127.0.0.1:{devtools}/json"))
                break
            except OSError:
                time.sleep(0.2)
        page = next(t for t in tabs if t["type"] == "page")["webSocketDebuggerUrl"]
        source = urllib.parse.quote(f"rerun+http://localhost:{grpc}/proxy", safe="")
        asyncio.run(capture(page, f"http://127.0.0.1:{web}/?url={source}", out, wait))
    finally:
        chrome.terminate()
        server.terminate()
        chrome.wait()
        server.wait()


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], *map(float, sys.argv[3:4]))
